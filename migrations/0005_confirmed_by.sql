-- `evaluations.confirmed` says who confirmed a result: 0 nobody yet, 1 another worker, 2 the coordinator's
-- own evaluation (or the coordinator computed it). Until now only the coordinator confirmed.
UPDATE evaluations SET confirmed = 2 WHERE confirmed = 1;
