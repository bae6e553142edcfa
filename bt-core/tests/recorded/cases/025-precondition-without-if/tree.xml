<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Precondition else="FAILURE">
      <AlwaysSuccess/>
    </Precondition>
  </BehaviorTree>
</root>
