<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Sequence>
      <RunningN n="{x}"/>
      <CheckBool value="{x}"/>
    </Sequence>
  </BehaviorTree>
</root>
