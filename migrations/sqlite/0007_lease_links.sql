-- The link quality of each leased robot as its holder last published it
-- (issue 13: any daemon's fleet view shows every robot's link). Portable
-- SQL: the same change is in migrations/postgres/0007_lease_links.sql.
-- link: JSON of the holder's link figures ('' before the first heartbeat
-- that publishes it); link_ms: when it was measured, ms since the Unix
-- epoch in the holder's clock.
ALTER TABLE robot_leases ADD COLUMN link TEXT NOT NULL DEFAULT '';
ALTER TABLE robot_leases ADD COLUMN link_ms BIGINT NOT NULL DEFAULT 0;
