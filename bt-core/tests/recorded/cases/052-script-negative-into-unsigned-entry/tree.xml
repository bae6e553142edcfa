<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Fallback><AlwaysSuccess/><Sleep msec="{u}"/></Fallback>
      <Script code="u := '-5'"/>
    </Sequence>
  </BehaviorTree>
</root>
