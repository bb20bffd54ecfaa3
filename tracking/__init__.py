"""Kalman-filtered tracks of static rocks; imports neither ``opal`` nor ``mapping``."""
