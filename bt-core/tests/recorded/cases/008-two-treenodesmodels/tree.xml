<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <AlwaysSuccess/>
  </BehaviorTree>
  <TreeNodesModel/>
  <TreeNodesModel/>
</root>
