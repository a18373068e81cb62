"""cov2pose.pose"""
