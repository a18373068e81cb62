"""cov2pose.data"""
