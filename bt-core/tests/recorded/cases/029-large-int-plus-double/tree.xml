<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Script code="a := 9007199254740993; b := a + 0.5"/>
  </BehaviorTree>
</root>
