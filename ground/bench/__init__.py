"""Benchmark suites (``python -m ground bench SUITE``), one module per suite, with the JSON result
format (``result``) and the README figure-table writer (``report``)."""
