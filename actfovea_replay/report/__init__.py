"""What every command writes and reads: report documents, their files and folders, hashes.

Below ``commands/`` so that ``viz``, ``regress`` and ``disturb`` can read and write the same
outputs without importing a command (docs/architecture.md).
"""
