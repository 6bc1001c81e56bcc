"""ocp-preview: coupled ZMP preview and hand impedance adaptation for humanoids."""
