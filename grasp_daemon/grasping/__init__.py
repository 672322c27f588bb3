"""What every detector's grasps share once proposed: the hand's geometry (:mod:`.hand`) and how well a
grasp tolerates the cell's pose uncertainty, friction and mass (:mod:`.robustness`)."""
