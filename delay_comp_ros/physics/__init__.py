"""Physics-engine plants behind the delay queues (a wheeled robot in PyBullet)."""
