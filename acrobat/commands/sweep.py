"""``acrobat sweep SWEEPFILE``: Monte Carlo and grid studies on Dask; the command lives with its
package, :mod:`acrobat.sweep.cli` (docs/sweeps.md)."""
from ..sweep.cli import NAME, add_parser, run

__all__ = ["NAME", "add_parser", "run"]
