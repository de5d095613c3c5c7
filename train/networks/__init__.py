"""The networks the learners train and what they read: population MLPs, the set encoder, the off-policy nets, the feature builders of the observation spec, and the zone shield."""
