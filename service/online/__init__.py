"""The pure per-run layer: follow one run sample by sample, predict, decide when to stop.

- :mod:`~flutterscope.online.settings`: :class:`TrackerSettings`, the tracker's options
  (the command line's and the recorded ``TrackerSettings`` message's).
- :mod:`~flutterscope.online.records`: what a tracker takes and gives (the run's
  description, blocks of samples, estimates and predictions).
- :mod:`~flutterscope.online.tracker`: :class:`RunTracker`, the identification of one run
  and its predictions on a schedule, with the estimator that
  :mod:`~flutterscope.online.estimator_setup` makes, the schedule of
  :mod:`~flutterscope.online.schedule` and the records of
  :mod:`~flutterscope.online.predictions`.
- :mod:`~flutterscope.online.monitor`: the convergence monitor behind the stop decision.
- :mod:`~flutterscope.online.points`: predictions at given dynamic pressures and the flutter
  point matched to an atmosphere (``analyze --dynamic-pressures``, ``--atmosphere``).
- :mod:`~flutterscope.online.analysis`: the offline analysis of a run's message stream with
  exactly the tracker the live service runs.

Like :mod:`flutterscope.model` and :mod:`flutterscope.ident`: no zenoh, no files, no clock.
"""
