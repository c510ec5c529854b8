"""pcckit.viz: drawing the robot: backbone and tendon geometry (`shape`), the browser viewer
(`view`) and its network guard (`webguard`)."""
