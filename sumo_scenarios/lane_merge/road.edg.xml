<?xml version="1.0" encoding="UTF-8"?>
<edges>
    <edge id="two_lanes" from="start" to="narrowing" numLanes="2" speed="40.0" width="3.2"/>
    <edge id="one_lane" from="narrowing" to="end" numLanes="1" speed="40.0" width="3.2"/>
</edges>
