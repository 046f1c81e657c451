"""Session-wide test settings shared by every folder of the suite."""

import torch


# The suite is many tiny models: one intra-op thread avoids OpenMP oversubscription on the 2-core CI machine
# (measured ~5x faster for the tuner battery) and keeps floating-point reductions in a fixed order.
torch.set_num_threads(1)
