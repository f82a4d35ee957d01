"""Monte-Carlo insertion campaigns: seeded trials with random misalignment, a resumable SQLite store,
local or Dask execution, statistics and a plotted report.

Modules: :mod:`.spec` (trial contract, misalignment and sweep parsing), :mod:`.seeds`, :mod:`.store`,
:mod:`.worker` (what runs in a worker), :mod:`.executors`, :mod:`.progress`, :mod:`.stats`,
:mod:`.campaign`, :mod:`.report`, :mod:`.commands` (argparse subcommands). Importing this package
imports only the trial contract; everything else loads when used.
"""

from .spec import TrialResult, TrialSpec

__all__ = ["TrialResult", "TrialSpec"]
