"""The ground station: per-wheel short-circuit detection and isolation from rover telemetry.

The pure core takes each wheel's timestamped current, speed and voltage. :mod:`.detector` holds
the default detector (a Kalman filter over the electrical parameters R, Ke and an offset,
calibrated on the first seconds of healthy driving, whose innovation feeds one-sided CUSUM tests
along the Model A and Model B fault signatures, then a model comparison that names the model
and estimates the shorted fraction); :mod:`.baseline` keeps the paper's speed Kalman filter for
comparison; :mod:`.lifecycle` turns statistics into suspected / confirmed / cleared alert
records; :mod:`.fdi` ties the four wheels, the lifecycles and the telemetry-loss watch of one
rover together. Time is always the telemetry's own timestamps, never the wall clock, so a
replayed log gives exactly the live alerts.
"""
