<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <LoopInt queue="4;5">
      <Counter/>
    </LoopInt>
  </BehaviorTree>
</root>
