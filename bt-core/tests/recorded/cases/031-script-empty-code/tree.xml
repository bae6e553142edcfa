<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code=""/>
      <Precondition if="" else="SUCCESS"><AlwaysFailure/></Precondition>
    </Sequence>
  </BehaviorTree>
</root>
