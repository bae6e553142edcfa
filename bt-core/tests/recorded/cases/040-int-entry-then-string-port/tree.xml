<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Sequence>
      <RunningN n="{x}"/>
      <BBCondition key="{x}"/>
    </Sequence>
  </BehaviorTree>
</root>
