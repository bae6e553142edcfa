<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Parallel success_count="-1" failure_count="1">
      <AlwaysSuccess name="A" _skipIf="s"/>
      <RunningN name="B" n="2"/>
    </Parallel>
  </BehaviorTree>
</root>
