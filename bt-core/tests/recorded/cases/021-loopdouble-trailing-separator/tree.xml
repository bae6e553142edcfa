<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Sequence>
      <LoopDouble queue="1.5;2.5;" value="{v}">
        <Counter/>
      </LoopDouble>
      <LoopString queue=";" value="{s}">
        <Counter key="empty"/>
      </LoopString>
    </Sequence>
  </BehaviorTree>
</root>
