<root BTCPP_format="4">
  <BehaviorTree ID="Sequence">
    <AlwaysSuccess/>
  </BehaviorTree>
</root>
