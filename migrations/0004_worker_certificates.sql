-- Under mutual TLS, the subject of the certificate each worker registered with (NULL without one), and of
-- the certificate a quarantined worker had: a certificate of a quarantined worker cannot register again.
ALTER TABLE workers ADD COLUMN certificate_subject TEXT;
ALTER TABLE quarantines ADD COLUMN certificate_subject TEXT;
