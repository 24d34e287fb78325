<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-17T12:17:57.221906+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="sumo_scenarios/own_network/source/ramp_curve.nod.xml"/>
        <edge-files value="sumo_scenarios/own_network/source/ramp_curve.edg.xml"/>
    </input>

    <output>
        <output-file value="sumo_scenarios/own_network/ramp_curve.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,-120.00,1350.00,550.00" origBoundary="0.00,-120.00,1350.00,550.00" projParameter="!"/>

    <edge id=":B_0" function="internal">
        <lane id=":B_0_0" index="0" speed="33.00" length="34.64" width="3.20" shape="803.96,2.20 797.16,1.80 786.66,1.63 776.16,1.59 769.33,1.60"/>
    </edge>
    <edge id=":B_1" function="internal">
        <lane id=":B_1_0" index="0" speed="29.00" length="43.93" width="3.20" shape="761.49,-10.89 768.93,-9.55 781.30,-7.62 794.62,-5.64 804.89,-4.13"/>
    </edge>
    <edge id=":B_2" function="internal">
        <lane id=":B_2_0" index="0" speed="6.80" length="20.12" width="3.20" shape="761.49,-10.89 767.23,-8.13 771.47,-3.93 772.68,-0.08 769.33,1.60"/>
    </edge>
    <edge id=":B_3" function="internal">
        <lane id=":B_3_0" index="0" speed="33.00" length="35.36" width="3.20" shape="769.33,-4.80 777.72,-4.90 787.15,-5.01 796.57,-4.85 804.89,-4.13"/>
        <lane id=":B_3_1" index="1" speed="33.00" length="35.36" width="3.20" shape="769.33,-1.60 777.64,-1.71 786.92,-1.83 796.17,-1.68 804.42,-0.97"/>
    </edge>

    <edge id="back_curve" from="C" to="B" priority="3" shape="1350.00,550.00 1325.00,343.00 1236.00,203.00 1111.00,93.60 961.00,23.70 800.00,0.00">
        <lane id="back_curve_0" index="0" speed="33.00" length="862.39" width="3.20" shape="1348.41,550.19 1323.46,343.55 1234.77,204.05 1110.12,94.95 960.54,25.25 803.96,2.20"/>
    </edge>
    <edge id="back_main" from="B" to="A" priority="3">
        <lane id="back_main_0" index="0" speed="33.00" length="769.33" width="3.20" shape="769.33,1.60 0.00,1.60"/>
    </edge>
    <edge id="curve" from="B" to="C" priority="3" shape="800.00,0.00 961.00,23.70 1111.00,93.60 1236.00,203.00 1325.00,343.00 1350.00,550.00">
        <lane id="curve_0" index="0" speed="33.00" length="868.72" width="3.20" shape="804.89,-4.13 962.39,19.05 1113.65,89.54 1239.68,199.84 1329.63,341.34 1354.77,549.42"/>
        <lane id="curve_1" index="1" speed="33.00" length="868.72" width="3.20" shape="804.42,-0.97 961.46,22.15 1111.88,92.25 1237.23,201.95 1326.54,342.45 1351.59,549.81"/>
    </edge>
    <edge id="main" from="A" to="B" priority="3">
        <lane id="main_0" index="0" speed="33.00" length="769.33" width="3.20" shape="0.00,-4.80 769.33,-4.80"/>
        <lane id="main_1" index="1" speed="33.00" length="769.33" width="3.20" shape="0.00,-1.60 769.33,-1.60"/>
    </edge>
    <edge id="ramp" from="R" to="B" priority="1">
        <lane id="ramp_0" index="0" speed="25.00" length="474.21" width="3.20" shape="300.37,-121.56 761.49,-10.89"/>
    </edge>

    <junction id="A" type="dead_end" x="0.00" y="0.00" incLanes="back_main_0" intLanes="" shape="0.00,0.00 0.00,3.20 0.00,0.00"/>
    <junction id="B" type="priority" x="800.00" y="0.00" incLanes="back_curve_0 ramp_0 main_0 main_1" intLanes=":B_0_0 :B_1_0 :B_2_0 :B_3_0 :B_3_1" shape="803.72,3.78 805.12,-5.72 795.88,-6.97 789.01,-7.74 783.35,-8.36 777.72,-9.14 770.95,-10.39 761.86,-12.44 761.12,-9.33 764.74,-8.44 767.46,-7.70 769.28,-7.13 770.20,-6.73 770.22,-6.48 769.33,-6.40 769.33,3.20 776.67,3.07 782.11,2.79 786.60,2.55 791.07,2.52 796.46,2.87">
        <request index="0" response="00000" foes="00100" cont="0"/>
        <request index="1" response="11000" foes="11000" cont="0"/>
        <request index="2" response="11001" foes="11001" cont="0"/>
        <request index="3" response="00000" foes="00110" cont="0"/>
        <request index="4" response="00000" foes="00110" cont="0"/>
    </junction>
    <junction id="C" type="dead_end" x="1350.00" y="550.00" incLanes="curve_0 curve_1" intLanes="" shape="1350.00,550.00 1356.35,549.23 1350.00,550.00"/>
    <junction id="R" type="dead_end" x="300.00" y="-120.00" incLanes="" intLanes="" shape="300.00,-120.00 300.75,-123.11"/>

    <connection from="back_curve" to="back_main" fromLane="0" toLane="0" via=":B_0_0" dir="s" state="M"/>
    <connection from="main" to="curve" fromLane="0" toLane="0" via=":B_3_0" dir="s" state="M"/>
    <connection from="main" to="curve" fromLane="1" toLane="1" via=":B_3_1" dir="s" state="M"/>
    <connection from="ramp" to="curve" fromLane="0" toLane="0" via=":B_1_0" dir="s" state="m"/>
    <connection from="ramp" to="back_main" fromLane="0" toLane="0" via=":B_2_0" dir="l" state="m"/>

    <connection from=":B_0" to="back_main" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":B_1" to="curve" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":B_2" to="back_main" fromLane="0" toLane="0" dir="l" state="M"/>
    <connection from=":B_3" to="curve" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":B_3" to="curve" fromLane="1" toLane="1" dir="s" state="M"/>

</net>
