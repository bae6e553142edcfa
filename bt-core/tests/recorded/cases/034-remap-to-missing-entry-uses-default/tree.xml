<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="ok := 1"/>
      <RunningN n="{n}"/>
    </Sequence>
  </BehaviorTree>
</root>
