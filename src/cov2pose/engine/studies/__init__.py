"""The studies room: demo, benchmark, ablations and Figure 1, each on one output folder."""
