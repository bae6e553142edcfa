<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="x := 1"/>
      <SubTree ID="Sub" _autoremap="true" x="50"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Script code="y := x + 1"/>
  </BehaviorTree>
</root>
