<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Fallback><AlwaysSuccess/><RunningN n="{a}"/><RunningN n="{b}"/><RunningN n="{c}"/><RunningN n="{e}"/></Fallback>
      <Script code="a := '3000000000'"/>
    </Sequence>
  </BehaviorTree>
</root>
