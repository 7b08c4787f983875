"""Studies: parameter sweeps and Monte Carlo runs of a scenario on Dask.

* :mod:`cosim.study.spec`: the study file (what varies), validated;
* :mod:`cosim.study.task`: one run in a worker, reduced to one results row;
* :mod:`cosim.study.engine`: the tasks on a Dask cluster (local or remote);
* :mod:`cosim.study.results`: results.parquet, study.md, study.png;
* :mod:`cosim.study.progress`: progress.json and the terminal bar.

``cosim sweep STUDY.toml`` (:mod:`cosim.cli.sweep`) is the command.
"""
from .spec import Study, StudyError, Task, load_study, parse_study

__all__ = ["Study", "StudyError", "Task", "load_study", "parse_study"]
