"""Rerun viewer layouts, each a function of the sensor list. Built in issue 7."""
