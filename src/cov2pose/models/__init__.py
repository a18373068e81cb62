"""cov2pose.models"""
