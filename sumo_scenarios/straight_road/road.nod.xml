<?xml version="1.0" encoding="UTF-8"?>
<!-- Straight road along +x: 2500 m: room for background traffic behind the platoons (starting at 700 m) and 30 s at 30 m/s ahead. -->
<nodes>
    <node id="start" x="0.0" y="0.0"/>
    <node id="end" x="2500.0" y="0.0"/>
</nodes>
