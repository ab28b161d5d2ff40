-- The device a participant joined from, as their page reported it: its kind (desktop, tablet,
-- phone) and its screen (`WIDTHxHEIGHT@DENSITY`, CSS pixels); empty for joins that did not say.
ALTER TABLE participants ADD COLUMN device TEXT;
ALTER TABLE participants ADD COLUMN screen TEXT;
