"""The paper's five-step parameter determination (``heli-sitl identify``).

Steps: :mod:`.measurements` (1 direct measurement, 2 ground tests), :mod:`.airfoils` (3 wind-tunnel
estimates), :mod:`.flight` (4 flight tests: pirouette and frequency-domain identification of Eqs 51-52),
:mod:`.finetune` (5 fine-tuning); :mod:`.pipeline` runs them on a measurements TOML and writes the
vehicle file, :mod:`.report` the Bode plots and tables. :mod:`.sweeps` flies hover sweeps and
pirouettes in-process on the model, :mod:`.synthetic` writes synthetic measurements of a known vehicle.
"""
