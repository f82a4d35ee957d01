"""Review tools: tree pictures, BehaviorTree.CPP / Groot2 export, tick-by-tick traces, an offline replay page.

Modules (one concept each): :mod:`.describe` (a tree as plain data),
:mod:`.display` (pictures), :mod:`.btcpp` (BT.CPP v4 XML), :mod:`.trace`
(record and read traces), :mod:`.btlog` (Groot2's FileLogger2 format),
:mod:`.replay` (the self-contained HTML page), :mod:`.failures` (traces of a
campaign's failed trials), :mod:`.commands` (the argparse subcommands).
"""
