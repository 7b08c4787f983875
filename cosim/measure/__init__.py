"""What the runs measure: the outcome rules and metrics, the swarm metrics."""
