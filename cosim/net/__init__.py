"""One plant process and one controller process per UAV, over MAVLink 2 / UDP.

``cosim run SCENARIO --transport udp`` (:mod:`cosim.net.orchestrator`, which
has the diagram) starts ``cosim plant --id I`` (:mod:`cosim.net.plant_proc`)
and ``cosim controller --id I`` (:mod:`cosim.net.controller_proc`) for every
UAV, relays the swarm's states, keeps the clock (lock step or real time),
records, supervises and stops them. The parts: :mod:`.options` (settings, one
default each), :mod:`.runkey`, :mod:`.children` and :mod:`.supervisor`
(processes), :mod:`.router`, :mod:`.clock` (lockstep / realtime policies),
:mod:`.viewer` (``--telemetry-out``), :mod:`.recorder` (the run loop's side),
:mod:`.impair` (the seeded network impairment of ``[net.impair]`` / ``--impair``).
The link layer is :mod:`cosim.transport`.
"""
