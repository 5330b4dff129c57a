"""vsc_ros: table look-up (TVSC) and integral (IVSC) variable structure control for robot arms."""
__version__ = "0.1.0"
