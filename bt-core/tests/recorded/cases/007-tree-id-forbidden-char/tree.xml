<root BTCPP_format="4">
  <BehaviorTree ID="my.tree">
    <AlwaysSuccess/>
  </BehaviorTree>
</root>
