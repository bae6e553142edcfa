<root BTCPP_format="4"><BehaviorTree ID="T"><Sequence><Script code="s := 'ab'"/><Repeat num_cycles="40"><Script code="s := s .. s"/></Repeat></Sequence></BehaviorTree></root>
