# One flower of a scenario; static for the whole episode.
int32 id
int32 row
int32 col
float64 pollen        # p_j
float64 priority      # rho_j: 0.3, 0.6 or 0.99 by default
int32 t_min           # first step of the window
int32 t_max           # last step of the window (inclusive)
bool hard             # w_j: no pollen outside the window
int32 owner           # the bee whose task set holds it
