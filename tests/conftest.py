import os

# Tests run on the CPU; keep XLA from grabbing every core's worth of threads per process.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
