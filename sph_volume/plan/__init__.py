"""Plan a frame on the CPU before anything is drawn: how much detail it gets from the work
budget (frame_budget.py), which particle goes into which slices with what weights
(splatting.py), and the exact kernel integrals those weights come from (footprint.py)."""
