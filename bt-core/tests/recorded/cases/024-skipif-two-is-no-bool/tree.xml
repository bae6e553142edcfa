<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Sequence>
      <AlwaysSuccess _skipIf="2"/>
    </Sequence>
  </BehaviorTree>
</root>
