"""Exchange formats: COLMAP, BAL and PATB to and from a block directory; PhotoModeler's
text export to one.

Each format module has an ``import_<format>`` that returns an :class:`Imported` block
(written with :func:`write_imported`) and an ``export_<format>`` that writes an
:class:`Oriented` block (from :func:`load_oriented`).  Conventions, units and what each
direction loses: ``docs/exchange.md``.
"""

from aerotri.exchange.common import Imported, Oriented, load_oriented, write_imported

__all__ = ["Imported", "Oriented", "load_oriented", "write_imported"]
