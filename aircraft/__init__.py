"""Plants behind one small interface (``aircraft.base``): the kinematic unicycle and JSBSim aircraft."""
