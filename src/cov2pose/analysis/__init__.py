"""cov2pose.analysis: the paper's Figure 1 study (``python -m cov2pose.analysis.figure1``)."""
