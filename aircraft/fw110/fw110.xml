<?xml version="1.0"?>
<!--
  fw110: a small electric fixed-wing UAV (Rascal 110 class, 6.58 kg, 2.8 m span, 18 in propeller),
  written for this project from the figures in reference/uav-datasheet.md (section 2).
  Units follow JSBSim conventions (structural frame: x aft, y right, z up, inches).
  There is deliberately no <output> element: the model writes no files.
  Differences from the data-sheet source: the 1.5 lb "fuel" of an electric aircraft is a point mass
  (ballast) rather than a tank, and the elevator drag term uses |delta_e| (drag never falls with
  trailing-edge-up elevator).
-->
<fdm_config name="fw110" version="2.0" release="BETA">

  <fileheader>
    <author> formation-sitl project </author>
    <description> Small electric fixed-wing UAV for software-in-the-loop swarm studies </description>
    <version> 1.0 </version>
  </fileheader>

  <metrics>
    <wingarea unit="FT2"> 10.57 </wingarea>
    <wingspan unit="FT"> 9.17 </wingspan>
    <chord unit="FT"> 1.15 </chord>
    <htailarea unit="FT2"> 1.69 </htailarea>
    <htailarm unit="FT"> 3.28 </htailarm>
    <vtailarea unit="FT2"> 1.06 </vtailarea>
    <vtailarm unit="FT"> 0.0 </vtailarm>
    <location name="AERORP" unit="IN">
      <x> 37.4 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
    <location name="EYEPOINT" unit="IN">
      <x> 20.0 </x> <y> 0.0 </y> <z> 5.0 </z>
    </location>
    <location name="VRP" unit="IN">
      <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
  </metrics>

  <mass_balance>
    <ixx unit="SLUG*FT2"> 1.95 </ixx>
    <iyy unit="SLUG*FT2"> 1.55 </iyy>
    <izz unit="SLUG*FT2"> 1.91 </izz>
    <ixy unit="SLUG*FT2"> 0.0 </ixy>
    <ixz unit="SLUG*FT2"> 0.0 </ixz>
    <iyz unit="SLUG*FT2"> 0.0 </iyz>
    <emptywt unit="LBS"> 13.0 </emptywt>
    <location name="CG" unit="IN">
      <x> 36.4 </x> <y> 0.0 </y> <z> 4.0 </z>
    </location>
    <pointmass name="ballast">
      <weight unit="LBS"> 1.5 </weight>
      <location unit="IN">
        <x> 36.36 </x> <y> 0.0 </y> <z> -1.894 </z>
      </location>
    </pointmass>
  </mass_balance>

  <ground_reactions>
    <contact type="BOGEY" name="LEFT_MAIN">
      <location unit="IN"> <x> 33.1 </x> <y> -9.9 </y> <z> -13.1 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 120.0 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 20.0 </damping_coeff>
      <max_steer unit="DEG"> 0.0 </max_steer>
      <brake_group> LEFT </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_MAIN">
      <location unit="IN"> <x> 33.1 </x> <y> 9.9 </y> <z> -13.1 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 120.0 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 20.0 </damping_coeff>
      <max_steer unit="DEG"> 0.0 </max_steer>
      <brake_group> RIGHT </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="TAIL_WHEEL">
      <location unit="IN"> <x> 68.9 </x> <y> 0.0 </y> <z> -3.0 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.02 </rolling_friction>
      <spring_coeff unit="LBS/FT"> 24.0 </spring_coeff>
      <damping_coeff unit="LBS/FT/SEC"> 20.0 </damping_coeff>
      <max_steer unit="DEG"> 360.0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
  </ground_reactions>

  <propulsion>
    <!-- The motor sits at x = 36 in; JSBSim uses only the thruster's location and orientation. -->
    <engine file="fw110_motor">
      <thruster file="fw110_prop">
        <location unit="IN"> <x> 1.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
        <orient unit="DEG"> <roll> 0.0 </roll> <pitch> 0.0 </pitch> <yaw> 0.0 </yaw> </orient>
      </thruster>
    </engine>
  </propulsion>

  <flight_control name="fw110 FCS">
    <!-- Commands are normalised to [-1, 1]; trims add before clipping. -->
    <channel name="Pitch">
      <summer name="fcs/pitch-trim-sum">
        <input> fcs/elevator-cmd-norm </input>
        <input> fcs/pitch-trim-cmd-norm </input>
        <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      </summer>
      <!-- zero-centred: [-1, 0] maps to [-0.35, 0] rad and [0, 1] to [0, 0.30] rad -->
      <aerosurface_scale name="fcs/elevator-control">
        <input> fcs/pitch-trim-sum </input>
        <range> <min> -0.35 </min> <max> 0.30 </max> </range>
        <output> fcs/elevator-pos-rad </output>
      </aerosurface_scale>
    </channel>

    <channel name="Roll">
      <summer name="fcs/roll-trim-sum">
        <input> fcs/aileron-cmd-norm </input>
        <input> fcs/roll-trim-cmd-norm </input>
        <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/left-aileron-control">
        <input> fcs/roll-trim-sum </input>
        <range> <min> -0.35 </min> <max> 0.35 </max> </range>
        <output> fcs/left-aileron-pos-rad </output>
      </aerosurface_scale>
      <pure_gain name="fcs/right-aileron-control">
        <input> fcs/left-aileron-pos-rad </input>
        <gain> -1.0 </gain>
        <output> fcs/right-aileron-pos-rad </output>
      </pure_gain>
    </channel>

    <channel name="Yaw">
      <summer name="fcs/yaw-trim-sum">
        <input> fcs/rudder-cmd-norm </input>
        <input> fcs/yaw-trim-cmd-norm </input>
        <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      </summer>
      <aerosurface_scale name="fcs/rudder-control">
        <input> fcs/yaw-trim-sum </input>
        <range> <min> -0.35 </min> <max> 0.35 </max> </range>
        <output> fcs/rudder-pos-rad </output>
      </aerosurface_scale>
    </channel>
  </flight_control>

  <aerodynamics>

    <axis name="LIFT">
      <function name="aero/force/CL_alpha">
        <description> Lift due to alpha (slope 5.0 /rad, CLmax 1.40 at 13.2 deg) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <table>
            <independentVar> aero/alpha-rad </independentVar>
            <tableData>
              -0.20  -0.75
               0.00   0.25
               0.23   1.40
               0.60   0.71
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/CL_de">
        <description> Lift due to elevator </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> fcs/elevator-pos-rad </property>
          <value> 0.2 </value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/CD0">
        <description> Drag at zero lift, against alpha </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <table>
            <independentVar> aero/alpha-rad </independentVar>
            <tableData>
              -1.57   1.500
              -0.26   0.056
               0.00   0.028
               0.26   0.056
               1.57   1.500
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/CDi">
        <description> Induced drag, 0.04 CL^2 on the total lift coefficient </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/cl-squared </property>
          <value> 0.04 </value>
        </product>
      </function>
      <function name="aero/force/CD_beta">
        <description> Drag due to sideslip </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <table>
            <independentVar> aero/beta-rad </independentVar>
            <tableData>
              -1.57   1.23
              -0.26   0.05
               0.00   0.00
               0.26   0.05
               1.57   1.23
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/CD_de">
        <description> Drag due to elevator: 0.03 per unit of |delta_e| / 0.3 rad (never negative) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <abs> <property> fcs/elevator-pos-rad </property> </abs>
          <value> 0.1 </value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/CY_beta">
        <description> Side force due to sideslip </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/beta-rad </property>
          <value> -1.0 </value>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/Cl_beta">
        <description> Roll due to sideslip (dihedral effect) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/beta-rad </property>
          <value> -0.10 </value>
        </product>
      </function>
      <function name="aero/moment/Cl_p">
        <description> Roll damping </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <value> -0.40 </value>
        </product>
      </function>
      <function name="aero/moment/Cl_r">
        <description> Roll due to yaw rate </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> 0.15 </value>
        </product>
      </function>
      <function name="aero/moment/Cl_da">
        <description> Roll due to aileron (left aileron angle), falling with Mach </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/left-aileron-pos-rad </property>
          <table>
            <independentVar> velocities/mach </independentVar>
            <tableData>
              0.0   0.130
              2.0   0.057
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/moment/Cl_dr">
        <description> Roll due to rudder </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> 0.01 </value>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/Cm_alpha">
        <description> Pitch due to alpha </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/alpha-rad </property>
          <value> -0.5 </value>
        </product>
      </function>
      <function name="aero/moment/Cm_q">
        <description> Pitch damping </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/ci2vel </property>
          <property> velocities/q-aero-rad_sec </property>
          <value> -12.0 </value>
        </product>
      </function>
      <function name="aero/moment/Cm_alphadot">
        <description> Pitch due to alpha rate </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/ci2vel </property>
          <property> aero/alphadot-rad_sec </property>
          <value> -7.0 </value>
        </product>
      </function>
      <function name="aero/moment/Cm_de">
        <description> Pitch due to elevator, falling with Mach </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> fcs/elevator-pos-rad </property>
          <table>
            <independentVar> velocities/mach </independentVar>
            <tableData>
              0.0  -0.500
              2.0  -0.275
            </tableData>
          </table>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/Cn_beta">
        <description> Yaw due to sideslip (weathercock stability) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/beta-rad </property>
          <value> 0.12 </value>
        </product>
      </function>
      <function name="aero/moment/Cn_r">
        <description> Yaw damping </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> -0.15 </value>
        </product>
      </function>
      <function name="aero/moment/Cn_dr">
        <description> Yaw due to rudder </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> -0.05 </value>
        </product>
      </function>
      <function name="aero/moment/Cn_da">
        <description> Adverse yaw due to aileron </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/left-aileron-pos-rad </property>
          <value> -0.03 </value>
        </product>
      </function>
      <function name="aero/moment/Cn_0">
        <description> Constant yaw moment (tail incidence) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <value> 0.0007 </value>
        </product>
      </function>
    </axis>

  </aerodynamics>

</fdm_config>
