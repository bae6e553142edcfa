<?xml version="1.0"?>
<!-- The template's task in a tree. Build the plugin and run it:
       cargo build --release -p custom-task-plugin
       sotbt run examples/custom-task-plugin/tree.xml \
         - -plugin target/release/libcustom_task_plugin.so
     (no space in "- -plugin"; XML comments cannot hold two dashes).
     The TCP must stay inside a sphere of 8 cm around (0.31, 0, 0.49) while it is sent to a
     goal outside it: it stops on the sphere's surface, the blocking goal times out, and the
     fallback then sends it to a point inside, which it reaches. -->
<root BTCPP_format="4" main_tree_to_execute="InTheSphere">
  <BehaviorTree ID="InTheSphere">
    <SoTSequence name="Stay inside">
      <KeepInSphere name="Sphere" center="0.31;0;0.49" radius="0.08" priority="1"/>
      <Fallback name="Goal or retreat">
        <!-- Each goal in its own SoTSequence: a goal that fails leaves the stack. -->
        <SoTSequence name="Try outside">
          <PositionBlocking name="Outside goal" target="0.5;0.2;0.4" threshold="0.001" timeout="2"/>
        </SoTSequence>
        <SoTSequence name="Retreat">
          <PositionBlocking name="Inside goal" target="0.33;0.03;0.47" threshold="0.002" timeout="5"/>
        </SoTSequence>
      </Fallback>
    </SoTSequence>
  </BehaviorTree>
</root>
