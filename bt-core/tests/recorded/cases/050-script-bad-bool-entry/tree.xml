<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Fallback><AlwaysSuccess/><CheckBool value="{t1}"/><CheckBool value="{t2}"/><CheckBool value="{t3}"/></Fallback>
      <Script code="t1 := 'maybe'"/>
    </Sequence>
  </BehaviorTree>
</root>
