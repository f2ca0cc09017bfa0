"""Studies: many objects x networks x view spheres x render settings in one command, resumable, on Dask.

* :mod:`.spec` -- the study file (TOML): :func:`load_study` checks it before any work.
* :mod:`.tasks` -- the units of work (:class:`~viewvote.study.tasks.ViewsTask`,
  :class:`~viewvote.study.tasks.PhotosTask`) and how a worker runs them.
* :mod:`.cluster` -- where they run: in process or on a Dask distributed cluster.
* :mod:`.run` -- :func:`run_study`: plan, compute what the result store lacks, summarise, report.
* :mod:`.summary` -- accuracy with Wilson intervals, view success per polar ring, confusions.
"""

from __future__ import annotations

from .run import StudyProgress, StudyResult, plan_study, run_study, scores_of
from .spec import Study, StudyFileError, StudyModel, StudyNetwork, load_study, suite_path

__all__ = [
    "Study",
    "StudyFileError",
    "StudyModel",
    "StudyNetwork",
    "StudyProgress",
    "StudyResult",
    "load_study",
    "plan_study",
    "run_study",
    "scores_of",
    "suite_path",
]
