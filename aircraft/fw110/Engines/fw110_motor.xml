<?xml version="1.0"?>
<!--
  fw110 electric motor, written for this project from the data sheet
  (reference/uav-datasheet.md, section 2.4): shaft power = throttle x rated power.
-->
<electric_engine name="fw110_motor">
  <power unit="WATTS"> 2207.27 </power>
</electric_engine>
