"""3D tracks from triangulated points: the Kalman tracker with Hungarian assignment
(:mod:`.kalman`), linking of broken tracks (:mod:`.linking`), motion smoothing and fits
(:mod:`.motion`), and the centre-of-mass corrections of a track (:mod:`.frontier`,
:mod:`.centre`)."""
