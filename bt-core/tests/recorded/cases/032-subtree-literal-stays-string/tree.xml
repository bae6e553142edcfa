<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SubTree ID="Sub" plus="+3" n="7"/>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Script code="a := plus; b := n"/>
  </BehaviorTree>
</root>
