"""OGBench four-cube world (issue 3). Import submodules directly; nothing here loads MuJoCo."""
