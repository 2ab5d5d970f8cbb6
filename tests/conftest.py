import os

# Keep torch/BLAS from oversubscribing the 2-core test machines.
os.environ.setdefault("OMP_NUM_THREADS", "1")
