"""cov2pose.viz"""
