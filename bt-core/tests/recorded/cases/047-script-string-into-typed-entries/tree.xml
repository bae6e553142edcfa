<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Fallback><AlwaysSuccess/><RunningN n="{a}"/><RunningN n="{b}"/><RunningN n="{c}"/><RunningN n="{e}"/></Fallback>
      <Fallback><AlwaysSuccess/><CheckBool value="{t1}"/><CheckBool value="{t2}"/><CheckBool value="{t3}"/></Fallback>
      <Fallback><AlwaysSuccess/><LoopDouble queue="" value="{d1}"><AlwaysSuccess/></LoopDouble><LoopDouble queue="" value="{d2}"><AlwaysSuccess/></LoopDouble><LoopDouble queue="" value="{d3}"><AlwaysSuccess/></LoopDouble></Fallback>
      <Fallback><AlwaysSuccess/><Sleep msec="{u}"/></Fallback>
      <Script code="a := '42'; b := '3.5'; c := 2.5; e := '-7'; t1 := 'TRUE'; t2 := '0'; t3 := 2; d1 := '2.5x'; d2 := '7'; d3 := 'inf'; u := '12'"/>
    </Sequence>
  </BehaviorTree>
</root>
