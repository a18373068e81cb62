"""cov2pose.render"""
