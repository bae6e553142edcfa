<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SubTree ID="Sub" speed="9" goal="a"/>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Script code="y := speed"/>
  </BehaviorTree>
  <TreeNodesModel>
    <SubTree ID="Sub">
      <input_port name="speed" default="5"/>
      <input_port name="goal"/>
    </SubTree>
  </TreeNodesModel>
</root>
