<root BTCPP_format="4">
  <include path="other.xml"/>
  <BehaviorTree ID="Main">
    <Sequence>
      <AlwaysSuccess/>
      <Inverter><SubTree ID="Helper"/></Inverter>
    </Sequence>
  </BehaviorTree>
</root>
