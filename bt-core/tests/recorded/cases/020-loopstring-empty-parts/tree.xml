<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <LoopString queue="a;;b;" value="{v}">
      <Counter/>
    </LoopString>
  </BehaviorTree>
</root>
