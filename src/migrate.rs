//! `evoadapt migrate`: upgrades a database file written by an older evoadapt to this release's schema,
//! keeping a copy of the file as it was, and says what this release cannot continue in it.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use evoadapt_coordinator::Store;
use evoadapt_coordinator::store::migrate_file;

use crate::output::{outln, printable};

/// `evoadapt migrate FILE`.
#[derive(Debug, Args)]
pub(crate) struct MigrateArgs {
    /// The database file (no coordinator may be writing it).
    pub(crate) db: PathBuf,
}

/// Upgrades the file (a no-op on one of this release's schema), then names its unfinished runs that
/// another simulator version started: they stay paused here.
pub(crate) async fn migrate(args: MigrateArgs) -> Result<()> {
    let db = &args.db;
    match migrate_file(db).await? {
        Some(upgrade) => outln!(
            "upgraded {} from schema {} to schema {}; the file as it was is kept as {} (the release that wrote it \
             can go on reading that copy)",
            db.display(),
            upgrade.from_schema,
            upgrade.to_schema,
            upgrade.backup.display()
        )?,
        None => outln!(
            "{} already has schema {}, this release's: nothing to do",
            db.display(),
            evoadapt_coordinator::store::newest_schema()
        )?,
    }
    for run in Store::open_read_only(db).await?.list_runs(None).await? {
        if let Some(held) = run.cannot_continue() {
            outln!("{}", printable(&held))?;
        }
    }
    Ok(())
}
