"""The project's MAVLink 2 dialect (``cosim.xml``: common.xml plus COSIM_STATE).

Import the generated module explicitly::

    from cosim.transport.dialect import cosim as mavlink

This package deliberately imports nothing, so that ``generate.py`` still runs
when ``cosim.py`` is missing or stale.
"""
