"""Studies: sweeps over velocity, damper and parameters, critical speeds and charts."""
