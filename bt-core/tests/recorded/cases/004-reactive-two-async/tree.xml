<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <ReactiveSequence>
      <AsyncSequence><AlwaysSuccess/></AsyncSequence>
      <AsyncSequence><AlwaysSuccess/></AsyncSequence>
    </ReactiveSequence>
  </BehaviorTree>
</root>
