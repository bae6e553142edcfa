<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Fallback><AlwaysSuccess/><LoopDouble queue="" value="{d1}"><AlwaysSuccess/></LoopDouble><LoopDouble queue="" value="{d2}"><AlwaysSuccess/></LoopDouble><LoopDouble queue="" value="{d3}"><AlwaysSuccess/></LoopDouble></Fallback>
      <Script code="d1 := 'abc'"/>
    </Sequence>
  </BehaviorTree>
</root>
