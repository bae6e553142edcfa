<root BTCPP_format="4">
  <BehaviorTree ID="Root">
    <AlwaysSuccess/>
  </BehaviorTree>
</root>
