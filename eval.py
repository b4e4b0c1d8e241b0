"""Replay a policy in CPU MuJoCo and measure the jump. Not implemented yet: the eval issue."""

import sys

if __name__ == "__main__":
    sys.exit("eval.py: not yet implemented (it needs a trained policy from train.py).")
