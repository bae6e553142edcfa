<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Script code="a := 9007199254740991 + 1; b := 3 + 4; c := 2.5 + 1"/>
  </BehaviorTree>
</root>
