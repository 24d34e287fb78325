<?xml version="1.0" encoding="UTF-8"?>
<!-- Two parallel lanes (index 0 = right, 1 = left), 3.2 m wide, speed limit 40 m/s. -->
<edges>
    <edge id="road" from="start" to="end" numLanes="2" speed="40.0" width="3.2"/>
</edges>
