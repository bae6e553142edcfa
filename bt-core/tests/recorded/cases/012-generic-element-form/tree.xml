<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Control ID="Sequence" name="S">
      <Action ID="Counter" name="C"/>
      <Condition ID="CheckBool" name="B" value="true"/>
      <Decorator ID="Inverter" name="I"><Action ID="AlwaysFailure"/></Decorator>
    </Control>
  </BehaviorTree>
</root>
