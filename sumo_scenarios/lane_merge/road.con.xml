<?xml version="1.0" encoding="UTF-8"?>
<!-- Only the right lane continues: the left lane (index 1) ends at the narrowing. -->
<connections>
    <connection from="two_lanes" to="one_lane" fromLane="0" toLane="0"/>
</connections>
