<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="x := 2"/>
      <BBCondition key="{x}"/>
      <RunningN n="{x}"/>
      <StatusFromBB key="{x}"/>
    </Sequence>
  </BehaviorTree>
</root>
