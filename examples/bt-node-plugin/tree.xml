<?xml version="1.0"?>
<!-- The four node types of the plugin in one tree:
       bt-trace run examples/bt-node-plugin/tree.xml --plugin target/debug/libbt_node_plugin.so
       sotbt run examples/bt-node-plugin/tree.xml --plugin target/debug/libbt_node_plugin.so
     CountTo runs for 3 ticks (c = 3), then RoundRobin gives one tick to each other child:
     3 is not a multiple of 2 (Negate makes that SUCCESS), and it is one of 3. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <RoundRobin>
      <CountTo n="3" count="{c}"/>
      <Negate>
        <IsMultipleOf value="{c}" of="2"/>
      </Negate>
      <IsMultipleOf value="{c}" of="3"/>
    </RoundRobin>
  </BehaviorTree>
</root>
