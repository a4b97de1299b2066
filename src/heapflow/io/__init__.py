"""Readers and writers: atomic file writes, HDF5 run store, netCDF fields, dumps."""
