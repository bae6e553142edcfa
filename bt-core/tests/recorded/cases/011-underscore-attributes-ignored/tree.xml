<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <Sequence _note="for the reader" _1="x">
      <Script code="a := 1" _private="yes"/>
      <Counter _x="1"/>
    </Sequence>
  </BehaviorTree>
</root>
