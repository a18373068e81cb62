"""cov2pose.spd"""
