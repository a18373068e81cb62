"""cov2pose.analysis"""
