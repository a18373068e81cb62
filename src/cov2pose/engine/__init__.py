"""cov2pose.engine"""
