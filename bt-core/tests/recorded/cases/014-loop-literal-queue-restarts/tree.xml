<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Repeat num_cycles="2">
      <LoopInt queue="1;2;3" value="{v}">
        <Counter/>
      </LoopInt>
    </Repeat>
  </BehaviorTree>
</root>
