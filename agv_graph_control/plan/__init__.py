"""Planning on the Y-graph's configuration space: the time-optimal bound T*(word) and its grids.

Below the controllers that need it (``patterns.time_tuned``, ``patterns.fin_patterns``): it takes
words as letter tuples of ``grammar.symbols`` / ``grammar.words`` and nothing above them.
"""
