<?xml version="1.0"?>
<!--
  fw110 fixed-pitch 18 in two-blade propeller, written for this project from the
  data sheet (reference/uav-datasheet.md, section 2.4). Thrust = C_T rho n^2 D^4,
  power = C_P rho n^3 D^5, both tabulated against the advance ratio J.
  The small polar moment of inertia needs a physics step of a few milliseconds.
-->
<propeller name="fw110_prop">
  <ixx unit="SLUG*FT2"> 0.00085 </ixx>
  <diameter unit="IN"> 18 </diameter>
  <numblades> 2 </numblades>
  <gearratio> 1.0 </gearratio>
  <minpitch> 30 </minpitch>
  <maxpitch> 30 </maxpitch>
  <p_factor> 1.0 </p_factor>

  <table name="C_THRUST" type="internal">
    <tableData>
      0.0   0.0776
      0.1   0.0744
      0.2   0.0712
      0.3   0.0655
      0.4   0.0588
      0.5   0.0518
      0.6   0.0419
      0.7   0.0318
      0.8   0.0172
      1.0  -0.0058
      1.4  -0.0549
    </tableData>
  </table>

  <table name="C_POWER" type="internal">
    <tableData>
      0.0   0.0902
      0.1   0.0893
      0.2   0.0880
      0.3   0.0860
      0.4   0.0810
      0.5   0.0742
      0.6   0.0681
      0.7   0.0572
      0.8   0.0467
      1.0   0.0167
      1.4  -0.0803
    </tableData>
  </table>
</propeller>
