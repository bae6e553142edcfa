<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Script code='a := "x"'/>
  </BehaviorTree>
</root>
