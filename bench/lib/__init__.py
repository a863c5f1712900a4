"""Helpers of bench/loop.py, kept apart so that `make bench`, which runs every bench/*.py, does not run them.

bench/loop.py puts the checkout first on sys.path and imports them as ``bench.lib.*``.
"""
