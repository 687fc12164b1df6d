"""granlab plugin: one example of each hook but containers (granlab-polygon-drum has that one).

The entry point names this module; pluggy registers the hook implementations it finds on
it, which are imported here from the module of each kind:

- ``rocking``: a rotation schedule (:mod:`.rocking`);
- ``pour``: a solver (:mod:`.pour`);
- ``stripes``: a species pattern (:mod:`.stripes`);
- ``inclinations``: a report kind (:mod:`.inclinations`).
"""

from .inclinations import granlab_reports
from .pour import granlab_solvers
from .rocking import granlab_schedules
from .stripes import granlab_species_patterns

__version__ = "0.1.0"
__all__ = ["granlab_reports", "granlab_schedules", "granlab_solvers", "granlab_species_patterns"]
