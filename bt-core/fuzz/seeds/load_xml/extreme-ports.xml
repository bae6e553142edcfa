<root BTCPP_format="4"><BehaviorTree ID="T"><Sequence>
  <Repeat num_cycles="-999999999999"><AlwaysSuccess/></Repeat>
  <RetryUntilSuccessful num_attempts="9223372036854775807"><AlwaysFailure/></RetryUntilSuccessful>
  <Timeout msec="1e300"><Sleep msec="18446744073709551615"/></Timeout>
  <Delay delay_msec="-1"><AlwaysSuccess/></Delay>
  <Script code="x := 1e308 * 10; y := 0/0; z := ~9.3e18"/>
</Sequence></BehaviorTree></root>
