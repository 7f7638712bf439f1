"""Tests of the articulated tools and their fixtures."""
