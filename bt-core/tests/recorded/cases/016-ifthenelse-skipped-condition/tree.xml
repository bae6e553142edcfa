<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <IfThenElse>
      <AlwaysSuccess _skipIf="true"/>
      <AlwaysSuccess/>
      <AlwaysFailure/>
    </IfThenElse>
  </BehaviorTree>
</root>
