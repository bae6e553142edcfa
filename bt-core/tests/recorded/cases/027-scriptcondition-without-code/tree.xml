<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <ScriptCondition/>
  </BehaviorTree>
</root>
