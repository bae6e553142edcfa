<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Timeout msec="30">
      <RunningN name="Long" n="1000"/>
    </Timeout>
  </BehaviorTree>
</root>
