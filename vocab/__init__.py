"""The vocabulary every package shares: zones, poses and frame transforms, log types.

Imports no project package, so ``opal``, ``tracking`` and ``mapping`` may all import it
(DESIGN.md's import rules; checked by import-linter).
"""
