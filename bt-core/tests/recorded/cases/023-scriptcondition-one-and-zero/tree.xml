<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Sequence>
      <ScriptCondition code="1"/>
      <Inverter><ScriptCondition code="0"/></Inverter>
      <ScriptCondition code="x:=1.0; x"/>
    </Sequence>
  </BehaviorTree>
</root>
