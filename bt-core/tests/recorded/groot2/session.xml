<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="x := 42; s := 'hi'; f := 2.5; b := true"/>
      <AlwaysSuccess name="A"/>
      <SubTree ID="Sub" name="sub1"/>
      <Sleep msec="20"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Script code="y := 1.5"/>
  </BehaviorTree>
</root>
