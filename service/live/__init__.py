"""The live shells around the core: the zenoh service behind ``watch``, the recorder, the
rerun view and its sinks, the helpers that start and stop child processes, and Ctrl-C and
SIGTERM as an event for the commands that must close their recordings whole."""
