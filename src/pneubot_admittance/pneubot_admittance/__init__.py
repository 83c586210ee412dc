"""pneubot_admittance."""
