<root BTCPP_format="4">
  <BehaviorTree ID="Main">
    <TryCatch><AlwaysSuccess/></TryCatch>
  </BehaviorTree>
</root>
