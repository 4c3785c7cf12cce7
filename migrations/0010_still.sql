-- The time the vehicle stood still (metric `still_s`, measured from evoadapt-sim/4 on): what Equation 5
-- does not see, and an objective a multi-objective run can minimise. Evaluations of earlier simulators did
-- not measure it and keep NULL, which reads as "not measured" (NaN), never as zero.
ALTER TABLE evaluations ADD COLUMN still_s REAL;
ALTER TABLE validations ADD COLUMN still_s REAL;
