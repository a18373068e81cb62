"""Shared by every test folder: this folder is on sys.path, so helper modules here (``bop_mutations``) import
by name from any test."""
