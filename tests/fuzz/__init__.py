"""Fuzz tests (hypothesis) of the file readers and of the command line."""
