"""Co-simulation of a UAV swarm flocking against a malicious agent.

Packages: ``cosim.plants`` (ideal, point-mass and JSBSim plants behind one
interface), ``cosim.flight`` (aircraft models and the feedback-linearisation
layer), the run loop, metrics, telemetry and the command line.
The flocking mathematics lives in the separate ``controllers`` package.
"""
