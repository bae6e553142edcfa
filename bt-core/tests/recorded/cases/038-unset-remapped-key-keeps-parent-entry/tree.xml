<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="a := 1; b := 2"/>
      <SubTree ID="Sub" k="{a}"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <UnsetBlackboard key="k"/>
  </BehaviorTree>
</root>
