<?xml version="1.0" encoding="UTF-8"?>
<!-- Two-lane road along +x that narrows to one lane at x = 1400 m. -->
<nodes>
    <node id="start" x="0.0" y="0.0"/>
    <node id="narrowing" x="1400.0" y="0.0" type="priority"/>
    <node id="end" x="3000.0" y="0.0"/>
</nodes>
