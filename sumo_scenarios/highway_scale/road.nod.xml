<?xml version="1.0" encoding="UTF-8"?>
<!-- Straight three-lane road along +x, 12 km: room for about 1,150 vehicles at the scale layout's 30 m headway per lane, with 30 s of driving ahead. -->
<nodes>
    <node id="start" x="0.0" y="0.0"/>
    <node id="end" x="12000.0" y="0.0"/>
</nodes>
