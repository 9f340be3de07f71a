"""Imported for its effect, by the forkserver of a sweep's process pool only
(``set_forkserver_preload``, :mod:`rampnet.experiments.executors`): the forkserver then dies
with the process that started it, whatever signal ends that one (SIGKILL included), and the
pool's workers, whose parent it is, with it. Never import it elsewhere."""
from rampnet.fileio import die_with_parent

die_with_parent()
