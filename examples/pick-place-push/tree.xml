<root BTCPP_format="4" main_tree_to_execute="PickPlacePush">
  <!-- The paper's experiment: pick a 40 mm cube, place it at the foot of a ramp, push it up onto
       the platform. The tree holds no number of the scene: the runner writes the scene's
       geometry to the blackboard before the first tick (metres and radians, robot base frame):
       table_z; ramp_foot (the middle of the slope's lower edge), ramp_direction (uphill,
       horizontal), ramp_angle, ramp_length, ramp_slope_length, ramp_width, ramp_top (where the
       platform starts), platform_height, platform_length, platform_width, and a box around
       ramp and platform (ramp_box_center, ramp_box_half_extents, ramp_box_rpy). "Read The
       Scene" turns them into goals and constraints with FramePoint (a point in a frame: an
       origin, a heading, a tilt) and a Script, so the same tree runs on any ramp the scene
       file describes.

       How it reads:
       - The camera's estimate arrives on the blackboard as cube_position / cube_orientation /
         cube_age (and cube_sigma, its uncertainty, when the camera is filtered) before every
         tick. The cube rests on the table (cube_rest_z), so the goals take their height from
         the scene and only x, y and yaw from the camera, whose depth error is its largest. ObjectGoal turns it into a goal relative to the cube (above it, at it, behind it
         along the ramp's direction), with the tool pointing down and the fingers square to the
         cube's faces, and a threshold that grows with the estimate's σ. Each ObjectGoal sits
         beside its Blocking goal in an SoTReactiveSequence, so a cube that moves while the arm
         reaches for it moves the goal in place: the local disturbance is the SoT's job.
       - Constraints (Non-Blocking, priority 1) stay for the whole operation: the wrist above the
         table, the tool within 0.3 rad of straight down (the cube stays level), the wrist clear
         of the ramp. The push adds its own: the TCP above the slope's plane, and above the
         platform while pushing along it.
       - Each attempt lifts the hand straight up from where it is, opens the fingers, moves
         the arm out of the camera's view (after a failure it may be hiding the cube) and
         waits until the camera sees the cube. A cube up
         the slope (a push that stopped half way) is pushed from there; any other is picked and
         placed first.
       - Pick: open, near the cube (on a fresh estimate), over it (an estimate the hand
         hides is trusted if it showed the cube lying still), down to it, close (FAILURE if
         the fingers close on nothing), note where the cube sits in the hand, lift.
       - Place: above the point before the ramp's foot, down until the cube is 3 mm above the
         table (from where it sits in the hand), open, up.
       - Push: behind the cube, close the fingers, then up the slope along a Line parallel to
         it, then along the platform. Each push goal runs in an SoTReactiveSequence behind the
         condition "Cube In Front" (the cube where the closed fingers push it): a cube that is
         taken away fails the push (after 0.5 s away: the estimate of a pushed cube may lag
         while the filter holds out a burst).
       - Recovery is the BT's: Operation is retried (RetryUntilSuccessful, 3 attempts) from
         Pick whenever anything below it fails (a lost grasp, the cube moved or fallen off the
         ramp), and ends with the check "Cube On Platform". `attempt` counts the tries.
       Every goal sits in an SoT-Control node, so its task is removed when it completes. -->
  <BehaviorTree ID="PickPlacePush">
    <Sequence name="Root">
      <Script name="No Attempt Yet" code="attempt := 0"/>
      <SubTree ID="ReadTheScene" _autoremap="true"/>
      <SoTSequence name="Experiment">
        <Plane name="Wrist Above Table" frame="flange;link7" normal="0;0;1" offset="{wrist_floor}" priority="1"/>
        <AxisCone name="Keep Level" frame="tcp" axis="0;0;1" direction="0;0;-1" angle="0.3" priority="1"/>
        <Distance name="Wrist Clear Of Ramp" frame="link7" radius="0.05" half_height="0.0"
                  obstacle="box" half_extents="{ramp_box_half_extents}" center="{ramp_box_center}"
                  rpy="{ramp_box_rpy}" d_min="0.03" priority="1"/>
        <RetryUntilSuccessful name="Retry From Pick" num_attempts="3">
          <Sequence name="Operation">
            <Script name="Count Attempt" code="attempt += 1"/>
            <!-- After a failure the hand may be low beside the cube (behind it on the slope):
                 it first rises straight up, so that the way home does not sweep the cube off
                 the ramp; then whatever the fingers still hold (a cube caught crooked) is let
                 go. -->
            <FramePose name="Where The Hand Is" frame="tcp" position="{hand_at}"/>
            <FramePoint name="Above The Hand" origin="{hand_at}" up="0.06" position="{hand_clear}"/>
            <SoTParallel name="Lift Clear" success_count="1" failure_count="1">
              <PositionBlocking name="Hand Up" target="{hand_clear}" priority="3" gain="3" threshold="0.01" timeout="3"/>
            </SoTParallel>
            <GripperOpen name="Let Go"/>
            <SoTSequence name="Clear The View">
              <!-- Below the way home, the arm's spare freedom drifts towards a rested posture,
                   so that no joint stays wound up against its limit after a long way round (a
                   cube near the base or far to the side) and traps the next goal. -->
              <Posture name="Rest Posture" q_ref="0;-0.785;0;-2.356;0;1.571;0.785" priority="4" gain="1"/>
              <PositionBlocking name="Home" target="0.35;0.0;0.40" priority="3" gain="3" threshold="0.02" timeout="6"/>
            </SoTSequence>
            <ObjectSeen name="Find Cube" timeout="5"/>
            <!-- A cube already up the slope (a push that stopped half way) is pushed from
                 where it is; one on the table, even at the foot, is picked and placed again
                 (which squares it to the ramp). -->
            <Fallback name="Cube To The Ramp">
              <ObjectInRegion name="Cube Near The Ramp" origin="{ramp_foot}" direction="{ramp_direction}"
                              min="{slope_region_min}" max="{slope_region_max}"/>
              <Sequence name="Pick And Place">
                <SubTree ID="Pick" _autoremap="true"/>
                <SubTree ID="Place" _autoremap="true"/>
              </Sequence>
            </Fallback>
            <SubTree ID="Push" _autoremap="true"/>
            <ObjectInRegion name="Cube On Platform" origin="{ramp_top}" direction="{ramp_direction}"
                            min="{platform_region_min}" max="{platform_region_max}" max_age="1.0"/>
          </Sequence>
        </RetryUntilSuccessful>
      </SoTSequence>
    </Sequence>
  </BehaviorTree>

  <BehaviorTree ID="ReadTheScene">
    <Sequence name="Read The Scene">
      <Script name="Scene Numbers"
              code="cube_rest_z := table_z + cube_size / 2; rest_origin := '0;0;' .. cube_rest_z; wrist_floor := table_z + 0.08; carry_floor := table_z + 0.07; push_stop := ramp_slope_length + 0.047; platform_hand_advance := platform_length / 2 - 0.045; platform_push_z := table_z + platform_height + 0.027; platform_region_min := '-0.005;' .. (0.005 - platform_width / 2) .. ';0.007'; platform_region_max := (platform_length - 0.008) .. ';' .. (platform_width / 2 - 0.005) .. ';0.037'; slope_region_min := '0.02;' .. (0.01 - ramp_width / 2) .. ';0.0'; slope_region_max := (ramp_length - 0.03) .. ';' .. (ramp_width / 2 - 0.01) .. ';' .. (platform_height + 0.04)"/>
      <FramePoint name="Above Place Point" origin="{ramp_foot}" direction="{ramp_direction}" along="-0.035" up="0.10"
                  position="{above_place}"/>
      <!-- The slope's frame: its normal, its uphill direction, the plane 1 cm above it. -->
      <FramePoint name="Slope Frame" origin="{ramp_foot}" direction="{ramp_direction}" tilt="{ramp_angle}" up="0.01"
                  x_axis="{slope_dir}" z_axis="{slope_normal}" plane_offset="{slope_floor}"/>
      <!-- The push's tool orientation: fingers closed, pointing down, square to the uphill
           direction. Its line is drawn through the cube where it was put (in "Push"). -->
      <FramePoint name="Push Orientation" origin="{ramp_foot}" direction="{ramp_direction}"
                  orientation="0;1;0;0" pose_orientation="{push_q}"/>
      <!-- The place's tool orientation: fingers across the uphill direction. The grasp is the
           one of the four square to the cube nearest it, so that the wrist need not turn while
           carrying (from near the base or far to the side it could not turn enough). -->
      <FramePoint name="Place Orientation" origin="{ramp_foot}" direction="{ramp_direction}"
                  orientation="0;0.70710678;-0.70710678;0" pose_orientation="{place_q}"/>
      <FramePoint name="Platform Floor" origin="{ramp_top}" direction="{ramp_direction}" up="0.017"
                  plane_offset="{platform_floor}"/>
      <FramePoint name="Back Off Point" origin="{ramp_foot}" direction="{ramp_direction}" along="0.06" up="0.22"
                  position="{away}"/>
    </Sequence>
  </BehaviorTree>

  <BehaviorTree ID="Pick">
    <SoTSequence name="Pick">
      <GripperOpen name="Open"/>
      <!-- While the cube is hidden (a hand carries it) or the filter has not yet accepted
           where it was put (its estimate then ages), "Cube In View" is RUNNING: the goal stays
           where it was and the Blocking goal cannot complete on a stale estimate. -->
      <SoTReactiveSequence name="Approach">
        <ObjectSeen name="Cube In View" timeout="4" max_age="0.2"/>
        <ObjectGoal name="Goal Above Cube" near_orientation="{place_q}" offset="0;0;0.10" height="{cube_rest_z}" deadband="0.005"
                    position="{pre_grasp}" orientation="{grasp_q}"/>
        <PoseBlocking name="Above Cube" position="{pre_grasp}" orientation="{grasp_q}" priority="3"
                      gain="3" threshold="0.04" timeout="8"/>
      </SoTReactiveSequence>
      <!-- Over the cube, the hand itself may hide it from the camera: the last few centimetres
           trust an estimate up to 3 s old if the hand is over it and it showed the cube lying
           on the table (a cube that a hand lifts is seen rising before it is hidden: then
           the approach waits for the camera). -->
      <SoTReactiveSequence name="Settle">
        <ReactiveFallback name="Cube Known">
          <Sequence name="Hidden By The Hand">
            <ObjectInRegion name="Cube Was Lying" origin="{rest_origin}" min="-10;-10;-0.008" max="10;10;0.008" max_age="3"/>
            <ObjectNearFrame name="Hand Over Cube" frame="tcp" offset="0;0;-0.10" tolerance="0.04"
                             patience="0" max_age="3"/>
          </Sequence>
          <ObjectSeen name="Cube Seen Again" timeout="4" max_age="0.2"/>
        </ReactiveFallback>
        <ObjectGoal name="Goal Over Cube" near_orientation="{place_q}" offset="0;0;0.10" height="{cube_rest_z}" deadband="0.005" max_age="3"
                    position="{pre_grasp}" orientation="{grasp_q}"
                    base_threshold="0.004" sigma_gain="2" max_threshold="0.010" threshold="{above_threshold}"/>
        <PoseBlocking name="Over Cube" position="{pre_grasp}" orientation="{grasp_q}" priority="3"
                      gain="3" threshold="{above_threshold}" timeout="6"/>
      </SoTReactiveSequence>
      <!-- The descent goes on only while the cube is where the hand settled over it, within
           what the open fingers take (22 mm either way): a cube moved meanwhile (or an
           estimate that drifted while the hand hid it) ends the attempt rather than drag the
           fingers sideways through it at table height; a burst of bad frames (0.3 s) does not. -->
      <SoTReactiveSequence name="Descend">
        <ObjectInRegion name="Cube Still Below" origin="{pre_grasp}" min="-0.022;-0.022;-0.12"
                        max="0.022;0.022;-0.08" max_age="10" patience="0.3"/>
        <ObjectGoal name="Goal At Cube" near_orientation="{place_q}" offset="0;0;0.0" height="{cube_rest_z}" deadband="0.005"
                    position="{grasp}" orientation="{grasp_q}" max_age="10"
                    base_threshold="0.002" sigma_gain="0.5" max_threshold="0.004" threshold="{grasp_threshold}"/>
        <PoseBlocking name="At Cube" position="{grasp}" orientation="{grasp_q}" priority="3"
                      gain="3" threshold="{grasp_threshold}" timeout="6"/>
      </SoTReactiveSequence>
      <GripperClose name="Grasp" force="20" min_width="0.03"/>
      <!-- Where the fingers hold the cube: the TCP's height now, less the height of the cube's
           centre (the grasp goal's), is where the cube sits in the hand; the place goal takes
           it into account. The cube is put down 35 mm before the foot, fingers across the
           uphill direction, and let go 3 mm above the table. -->
      <FramePose name="Grasp Height" frame="tcp" z="{grasp_tcp_z}"/>
      <FramePoint name="Cube Centre Height" origin="{grasp}" z="{grasp_cube_z}"/>
      <Script name="Place Height" code="place_z := cube_rest_z + (grasp_tcp_z - grasp_cube_z) + 0.003"/>
      <FramePoint name="Place Point" origin="{ramp_foot}" direction="{ramp_direction}" along="-0.035" height="{place_z}"
                  orientation="0;0.70710678;-0.70710678;0" position="{place_at}" pose_orientation="{place_q}"/>
      <FramePoint name="Lift Point" origin="{grasp}" up="0.13" position="{lift}"/>
      <SoTReactiveSequence name="Lift">
        <GripperHolding name="Cube Grasped" min_width="0.03"/>
        <PositionBlocking name="Up" target="{lift}" priority="3" gain="3" threshold="0.01" timeout="6"/>
      </SoTReactiveSequence>
    </SoTSequence>
  </BehaviorTree>

  <BehaviorTree ID="Place">
    <SoTSequence name="Place">
      <SoTReactiveSequence name="Carry">
        <GripperHolding name="Still Grasped" min_width="0.03"/>
        <!-- A goal far away is more than the joints' speed limits allow in one straight line:
             the solver then gives up part of its direction, and the held cube must not be the
             part that reaches the table. -->
        <Plane name="Carry Height" frame="tcp" normal="0;0;1" offset="{carry_floor}" priority="2"/>
        <PoseBlocking name="Above Ramp Foot" position="{above_place}" orientation="{place_q}"
                      priority="3" gain="3" threshold="0.004" timeout="8"/>
      </SoTReactiveSequence>
      <SoTReactiveSequence name="Lower">
        <GripperHolding name="Held" min_width="0.03"/>
        <PoseBlocking name="At Ramp Foot" position="{place_at}" orientation="{place_q}"
                      priority="3" gain="3" threshold="0.002" timeout="6"/>
      </SoTReactiveSequence>
      <GripperOpen name="Release"/>
      <SoTParallel name="Leave" success_count="1" failure_count="1">
        <PositionBlocking name="Up From Cube" target="{above_place}" priority="3" gain="3" threshold="0.01" timeout="6"/>
      </SoTParallel>
    </SoTSequence>
  </BehaviorTree>

  <BehaviorTree ID="Push">
    <SoTSequence name="Push">
      <!-- The TCP 1 cm above the slope's plane for the whole push. -->
      <Plane name="Above The Slope" frame="tcp" normal="{slope_normal}" offset="{slope_floor}" priority="1"/>
      <GripperClose name="Close For Push" force="20" min_width="0"/>
      <SoTReactiveSequence name="Go Behind">
        <ObjectGoal name="Goal Above Behind" offset="-0.045;0;0.08" height="{cube_rest_z}" deadband="0.005" direction="{ramp_direction}" position="{above_behind}"/>
        <PoseBlocking name="Above Behind Cube" position="{above_behind}" orientation="{push_q}"
                      priority="3" gain="3" threshold="0.005" timeout="6"/>
      </SoTReactiveSequence>
      <SoTReactiveSequence name="Lower Behind">
        <ObjectGoal name="Goal Behind" offset="-0.045;0;-0.008" height="{cube_rest_z}" deadband="0.005" direction="{ramp_direction}" position="{behind}" max_age="10"/>
        <PoseBlocking name="Behind Cube" position="{behind}" orientation="{push_q}"
                      priority="3" gain="3" threshold="0.003" timeout="6"/>
      </SoTReactiveSequence>
      <!-- From behind the cube where it is, along a line parallel to the slope, to where the
           cube has passed the slope's top edge; then along the platform to its middle. -->
      <FramePoint name="Slope Top Goal" origin="{behind}" direction="{ramp_direction}" tilt="{ramp_angle}"
                  along="{push_stop}" position="{slope_top_goal}"/>
      <FramePoint name="Platform Line" origin="{slope_top_goal}" direction="{ramp_direction}"
                  height="{platform_push_z}" position="{platform_line}"/>
      <!-- The platform's goal is the scene's, not the estimate's: the hand stops 45 mm (the
           cube's centre in front of it) short of the platform's middle, wherever the camera
           put the cube when the push began. -->
      <FramePoint name="Platform Goal" origin="{ramp_top}" direction="{ramp_direction}"
                  along="{platform_hand_advance}" height="{platform_push_z}" position="{platform_goal}"/>
      <SoTReactiveSequence name="Push Up The Slope">
        <ObjectNearFrame name="Cube In Front" frame="tcp" offset="0.045;0;-0.005" direction="{ramp_direction}"
                         tolerance="0.05" patience="0.5" max_age="1.0"/>
        <Line name="Along The Slope" point="{behind}" direction="{slope_dir}" priority="2"/>
        <PositionBlocking name="Slope Top" target="{slope_top_goal}" priority="3" gain="0.8" threshold="0.005" timeout="12"/>
      </SoTReactiveSequence>
      <SoTReactiveSequence name="Push Along The Platform">
        <Plane name="Above The Platform" frame="tcp" normal="0;0;1" offset="{platform_floor}" priority="1"/>
        <ObjectNearFrame name="Cube Still In Front" frame="tcp" offset="0.045;0;-0.01" direction="{ramp_direction}"
                         tolerance="0.05" patience="0.5" max_age="1.0"/>
        <Line name="Along The Platform" point="{platform_line}" direction="{ramp_direction}" priority="2"/>
        <PositionBlocking name="Platform Middle" target="{platform_goal}" priority="3" gain="0.8" threshold="0.01" timeout="10"/>
      </SoTReactiveSequence>
      <SoTParallel name="Back Off" success_count="1" failure_count="1">
        <PositionBlocking name="Away" target="{away}" priority="3" gain="3" threshold="0.01" timeout="6"/>
      </SoTParallel>
    </SoTSequence>
  </BehaviorTree>
</root>
