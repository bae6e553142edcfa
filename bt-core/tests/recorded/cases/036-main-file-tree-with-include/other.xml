<root BTCPP_format="4">
  <BehaviorTree ID="Helper">
    <AlwaysFailure/>
  </BehaviorTree>
</root>
