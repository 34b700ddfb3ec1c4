"""The device-resident search (Algorithm 1 and Table 1's variants).

* :mod:`.config`: :class:`SearchConfig` and the variants as data (no Warp: ``import
  warpose.search.config`` does not start it).
* :mod:`.model`: :class:`SearchModel`, what a search reads (skeleton tables, clouds, sizes).
* :mod:`.state`: :class:`SearchState`, every array the search changes, on the device.
* :mod:`.step`: the launches, one host function per domain, and :func:`step` (a generation).
* :mod:`.schedule`: generations and costs in evaluations.
* :mod:`.launch`: the launch policy (CUDA graphs, CPU threads).
* :mod:`.run`: :func:`run_search`.
* :mod:`.streams`: the host twin of the device's counter-based random streams.

The runner (``Search``, ``SearchOutcome``, ``run_search``) is loaded on first use (PEP 562,
:func:`__getattr__`), so that the settings can be read where Warp is not imported.
"""

from .config import MAX_BUDGET, MAX_SEED, VARIANT_TABLE, VARIANTS, SearchConfig, Variant

__all__ = ["SearchConfig", "Variant", "VARIANTS", "VARIANT_TABLE", "MAX_BUDGET", "MAX_SEED", "Search",
           "SearchOutcome", "run_search"]

_RUNNER = ("Search", "SearchOutcome", "run_search")


def __getattr__(name):
    """The runner, lazily (PEP 562): ``warpose.search.run`` imports Warp."""
    if name in _RUNNER:
        from . import run

        return getattr(run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
