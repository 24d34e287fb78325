"""dynaroute-sumo."""
