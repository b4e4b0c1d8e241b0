"""Train a jumping policy. Not implemented yet: the SAC issue builds it."""

import sys

if __name__ == "__main__":
    sys.exit("train.py: not yet implemented (the on-device SAC is the next issue to land).")
