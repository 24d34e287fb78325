<?xml version="1.0" encoding="UTF-8"?>
<!-- The user's own demand. SUMO drives these vehicles (Krauss, its own lane changes); the
     co-simulator treats them as background traffic (they beacon and may relay data).
     platoon_path is the route the platoons drive (scenario.toml: network.route_id). -->
<routes>
    <vType id="car" length="5.0" width="1.8" maxSpeed="30.0" accel="2.6" decel="4.5"
           sigma="0.5" color="160,160,160"/>
    <route id="platoon_path" edges="main curve"/>
    <route id="oncoming" edges="back_curve back_main"/>
    <route id="on_ramp" edges="ramp curve"/>
    <!-- oncoming traffic on the one-lane road back, every 4 s -->
    <flow id="oncoming" type="car" route="oncoming" begin="0" end="30" period="4"
          departSpeed="max" departLane="best"/>
    <!-- ramp traffic: the first car reaches the bend after the platoons have passed it -->
    <flow id="ramp_car" type="car" route="on_ramp" begin="0" end="30" period="6"
          departSpeed="20" departLane="best"/>
</routes>
