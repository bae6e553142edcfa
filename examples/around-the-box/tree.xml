<root BTCPP_format="4" main_tree_to_execute="AroundTheBox">
  <!-- The plugin task types in one tree: the Panda's hand (a capsule on flange and link7) keeps
       2 cm from a box (Distance) with the gripper within 0.3 rad of vertical (AxisCone) while it
       reaches behind the box, then moves aside, level with the box, and turns the hand so that
       its fingers' axis (the TCP's y) points at the box (Gaze). The Gaze is met, not only tried: the cone keeps the
       hand's z within 0.3 rad of vertical, so the line of sight is horizontal (from the TCP,
       at the box's height); link7's z, or a line of sight from link7's origin 20 cm above the
       TCP, would fight the cone and end about 30 to 58 degrees off.
       The box lies on the straight way to the first goal: without Avoid Box the hand goes
       through it. Run: sotbt run examples/around-the-box/tree.xml
       Each goal sits in its own SoTParallel, which removes it once reached; a goal left on the
       stack by a plain Sequence would keep pulling at the same priority as the next one. -->
  <BehaviorTree ID="AroundTheBox">
    <SoTParallel name="Root">
      <Distance name="Avoid Box" frame="flange;link7" radius="0.05" half_height="0.05" shape_offset="0;0;-0.05"
                center="0.45;0.0;0.37" half_extents="0.04;0.15;0.04" d_min="0.02" range="0.3"/>
      <AxisCone name="Keep Upright" angle="0.3"/>
      <Sequence name="Sequence">
        <SoTParallel name="Behind">
          <PositionBlocking name="Go Behind the Box" target="0.58;0.0;0.25" threshold="0.002" timeout="10"/>
        </SoTParallel>
        <SoTParallel name="Aside">
          <Gaze name="Look at the Box" frame="tcp" axis="0;1;0" target="0.45;0.0;0.37" priority="4"/>
          <PositionBlocking name="Go Aside" target="0.45;0.25;0.37" threshold="0.002" timeout="10"/>
        </SoTParallel>
      </Sequence>
    </SoTParallel>
  </BehaviorTree>
</root>
