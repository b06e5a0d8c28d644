"""Reports: built from the results of a run and rendered for people and tools.

* :mod:`~aerotri.report.build`: the JSON-ready reports (schemas ``aerotri.block/2``,
  ``aerotri.strip/2``, ``aerotri.ro/2``) and their CSV files; JSON text and atomic writes;
* :mod:`~aerotri.report.rows`: long lists of flat rows encoded column by column;
* :mod:`~aerotri.report.tables`: aligned plain-text tables for the terminal;
* :mod:`~aerotri.report.html`: report.html; :mod:`~aerotri.report.plot` and
  :mod:`~aerotri.report.plan_plot`: PNG figures (matplotlib, imported lazily);
* :mod:`~aerotri.report.provenance`: where a report came from.

Every field: docs/outputs.md.  Files are written through :mod:`aerotri.io.atomic`.
"""
