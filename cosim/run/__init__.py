"""One run: plan it, start its transport, run the loop, write what it measured.

:func:`execute` is the whole of ``cosim run``; :mod:`cosim.run.transports` is the table of
transports and :mod:`cosim.run.detections` the detecting laws' summary.
"""
from cosim.run.execute import (RunOptions, StopRequest, default_out_dir, execute, handle_signals,
                               with_command_limit)

__all__ = ["RunOptions", "StopRequest", "default_out_dir", "execute", "handle_signals",
           "with_command_limit"]
