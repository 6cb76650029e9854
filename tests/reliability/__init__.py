# A package so that test_checkpoints.py here and tests/models/test_checkpoints.py can both be
# collected (pytest's default import mode needs unique module names outside packages).
