<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <ReactiveSequence>
      <BBCondition key="go"/>
      <LoopInt queue="1;2;3" value="{v}">
        <Sequence><Counter/><RunningN n="1"/></Sequence>
      </LoopInt>
    </ReactiveSequence>
  </BehaviorTree>
</root>
