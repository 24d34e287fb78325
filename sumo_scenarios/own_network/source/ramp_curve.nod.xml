<?xml version="1.0" encoding="UTF-8"?>
<!-- A two-lane road that bends left after 800 m, an on-ramp joining at the bend, and a
     one-lane road back. Source of ramp_curve.net.xml (see ../README.md). -->
<nodes>
    <node id="A" x="0.0" y="0.0"/>
    <node id="B" x="800.0" y="0.0" type="priority"/>
    <node id="C" x="1350.0" y="550.0"/>
    <node id="R" x="300.0" y="-120.0"/>
</nodes>
