<?xml version="1.0" encoding="UTF-8"?>
<!-- Straight road along +x: 1500 m, enough for 30 s at 30 m/s from the start positions. -->
<nodes>
    <node id="start" x="0.0" y="0.0"/>
    <node id="end" x="1500.0" y="0.0"/>
</nodes>
