<?xml version="1.0" encoding="UTF-8"?>
<!-- Three parallel lanes (index 0 = right), 3.2 m wide, speed limit 40 m/s. -->
<edges>
    <edge id="road" from="start" to="end" numLanes="3" speed="40.0" width="3.2"/>
</edges>
