"""matplotlib's pyplot on the Agg backend (no display): imported by the run's plot workers' fork server ahead of
the run (shovelsim.studies.report_run), so each worker starts with it loaded."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot  # noqa: E402,F401  (loaded here for the workers forked from this process)
