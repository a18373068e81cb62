"""cov2pose.analysis: the paper's Figure 1 study (``python -m cov2pose.analysis.figure1``) and which part of
an estimated pose fails ADD(-S) (``python -m cov2pose.analysis.error_split``)."""
