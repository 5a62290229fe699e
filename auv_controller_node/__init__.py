"""auv_controller: the stern-plane command from a control law chosen at run time."""
