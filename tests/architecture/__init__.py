"""Tests of the code's shape: import contracts, lazy imports, a light web process."""
