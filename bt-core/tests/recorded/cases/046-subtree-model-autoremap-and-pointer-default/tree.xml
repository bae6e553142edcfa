<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="g := 3"/>
      <SubTree ID="Sub" _autoremap="true"/>
      <SubTree ID="Sub2"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Script code="y := g"/>
  </BehaviorTree>
  <BehaviorTree ID="Sub2">
    <Script code="z := goal + 1"/>
  </BehaviorTree>
  <TreeNodesModel>
    <SubTree ID="Sub">
      <input_port name="goal"/>
    </SubTree>
    <SubTree ID="Sub2">
      <input_port name="goal" default="{g}"/>
    </SubTree>
  </TreeNodesModel>
</root>
