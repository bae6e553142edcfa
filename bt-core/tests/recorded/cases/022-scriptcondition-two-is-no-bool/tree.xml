<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <ScriptCondition code="2"/>
  </BehaviorTree>
</root>
