"""Evaluation of the PSP3 controllers: the paper's experiments, measures and report.

Modules: ``measures`` (one episode's measures, Eq. 18), ``runner`` (one seeded run),
``storage`` (atomic files, resume), ``stats`` (aggregation over seeds),
``experiments`` (Table 2, Fig. 12, Table 3, Figs. 9-11 as sets of runs), ``plots``,
``report`` and ``cli`` (``psp3-eval``).
"""
