"""``catheter-sim reproduce``: the thesis' tables and key figures re-run on the simulated bench.

Harness code: it composes the project's own experiments, scenarios, studies and models (one
small module per thesis chapter, each a list of row producers) and writes a report beside the
thesis' numbers (``shared/reference/thesis_tables.json``):

* ``rows`` — one result row and how its ``pass`` follows from ``measured`` and ``tolerance``;
* ``context`` — what several producers share in one run (recorded calibration sessions, the
  calibration fitted from them, scenario runs), each computed once;
* ``ch2`` … ``ch6``, ``beyond`` — the producers;
* ``report`` — ``results.json``, ``report.md`` and the PNG figures;
* ``runner`` — runs the producers with a progress bar.
"""
