<root BTCPP_format="4" main_tree_to_execute="FrameworkExample">
  <!-- The paper's framework example: a Panda on a table near a wall visits two points.
       Geometry (metres, base frame): table top z = 0.05; wall at y = 0.30, allowed y ≤ 0.30,
       for the TCP and the wrist (link7, flange), which would cross it on the way to Point1;
       Point1 (0.15, 0.28, 0.30) close to the wall; Point2 (0.50, -0.10, 0.15) away from it,
       reached along the line through both points. -->
  <BehaviorTree ID="FrameworkExample">
    <SoTParallel name="Root">
      <Plane name="Avoid Table" frame="tcp" normal="0;0;1" offset="0.05" priority="1"/>
      <ReactiveSequence name="Sequence">
        <Fallback name="Fallback">
          <CheckFlag name="Has Point1 Been Visited" key="point1_visited"/>
          <SoTParallel name="Visit Point1">
            <Plane name="Avoid Wall" frame="tcp;link7;flange" normal="0;-1;0" offset="-0.30" priority="1"/>
            <PositionBlocking name="Go to Point1" target="0.15;0.28;0.30" gain="3" priority="3"
                              threshold="0.002" timeout="15" _onSuccess="point1_visited := true"/>
          </SoTParallel>
        </Fallback>
        <SoTParallel name="Visit Point2">
          <Line name="Follow Line" point="0.15;0.28;0.30" direction="0.35;-0.38;-0.15" priority="2"/>
          <PositionBlocking name="Go to Point2" target="0.50;-0.10;0.15" gain="3" priority="3"
                            threshold="0.002" timeout="15"/>
        </SoTParallel>
      </ReactiveSequence>
    </SoTParallel>
  </BehaviorTree>
</root>
