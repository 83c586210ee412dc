"""pneubot_sim."""
