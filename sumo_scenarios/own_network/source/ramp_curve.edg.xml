<?xml version="1.0" encoding="UTF-8"?>
<!-- main: 2 lanes, 800 m straight; curve: 2 lanes, a left bend of radius about 550 m;
     ramp: 1 lane, joins at B (lower priority); back_*: 1 lane the other way. -->
<edges>
    <edge id="main" from="A" to="B" numLanes="2" speed="33.0" width="3.2" priority="3"/>
    <edge id="curve" from="B" to="C" numLanes="2" speed="33.0" width="3.2" priority="3"
          shape="800.0,0.0 961.0,23.7 1111.0,93.6 1236.0,203.0 1325.0,343.0 1350.0,550.0"/>
    <edge id="ramp" from="R" to="B" numLanes="1" speed="25.0" width="3.2" priority="1"/>
    <edge id="back_curve" from="C" to="B" numLanes="1" speed="33.0" width="3.2" priority="3"
          shape="1350.0,550.0 1325.0,343.0 1236.0,203.0 1111.0,93.6 961.0,23.7 800.0,0.0"/>
    <edge id="back_main" from="B" to="A" numLanes="1" speed="33.0" width="3.2" priority="3"/>
</edges>
