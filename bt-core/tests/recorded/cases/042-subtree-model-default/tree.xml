<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SubTree ID="Sub"/>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Script code="y := speed"/>
  </BehaviorTree>
  <TreeNodesModel>
    <SubTree ID="Sub">
      <input_port name="speed" default="5"/>
    </SubTree>
  </TreeNodesModel>
</root>
