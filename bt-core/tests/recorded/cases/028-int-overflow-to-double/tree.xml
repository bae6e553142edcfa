<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Script code="x := 9223372036854775807 + 1"/>
  </BehaviorTree>
</root>
