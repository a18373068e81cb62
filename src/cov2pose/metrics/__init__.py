"""cov2pose.metrics"""
