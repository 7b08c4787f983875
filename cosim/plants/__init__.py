"""Plants: the swarm's dynamics behind one interface (see :mod:`cosim.plants.base`)."""
