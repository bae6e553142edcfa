<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Script/>
  </BehaviorTree>
</root>
