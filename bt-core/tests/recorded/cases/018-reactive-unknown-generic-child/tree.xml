<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <ReactiveSequence>
      <Action ID="AlwaysSuccess"/>
    </ReactiveSequence>
  </BehaviorTree>
</root>
