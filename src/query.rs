//! The queries of stored records — `campaigns`, `runs`, `history`, `lineage`, `best` and `audit` — on a
//! live coordinator or a database file: their arguments and runs.

use anyhow::Result;
use clap::Args;

use crate::args::Source;
use crate::backend::{genome_id, run_id};
use crate::output::{self, print_genomes, print_history, print_runs};

#[derive(Debug, Args)]
pub(crate) struct QueryArgs {
    #[command(flatten)]
    pub(crate) source: Source,
}

#[derive(Debug, Args)]
pub(crate) struct RunQuery {
    /// Run id.
    pub(crate) run: u64,
    #[command(flatten)]
    pub(crate) source: Source,
}

#[derive(Debug, Args)]
pub(crate) struct GenomeQuery {
    /// Genome id.
    pub(crate) genome: u64,
    /// Only ancestors up to this many generations of parents back (1: the parents) [default: all].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub(crate) depth: Option<u32>,
    #[command(flatten)]
    pub(crate) source: Source,
}

#[derive(Debug, Args)]
pub(crate) struct BestQuery {
    /// Run id.
    pub(crate) run: u64,
    /// How many genomes.
    #[arg(long, default_value_t = 1)]
    pub(crate) limit: u32,
    /// List by training fitness only; by default the adapter the run reports (chosen on validation
    /// scenarios) comes first.
    #[arg(long)]
    pub(crate) by_training: bool,
    #[command(flatten)]
    pub(crate) source: Source,
}

/// `evoadapt campaigns`.
pub(crate) async fn campaigns(args: QueryArgs) -> Result<()> {
    let campaigns = args.source.location.open().await?.list_campaigns().await?;
    output::print_campaigns(&campaigns, args.source.json)
}

/// `evoadapt runs`.
pub(crate) async fn runs(args: QueryArgs) -> Result<()> {
    let runs = args.source.location.open().await?.list_runs().await?;
    print_runs(&runs, args.source.json)
}

/// `evoadapt history`: the table, then why the run failed, if it did.
pub(crate) async fn history(args: RunQuery) -> Result<()> {
    let mut source = args.source.location.open().await?;
    let run = source.run(run_id(args.run)?).await?;
    print_history(&source.history(run.run_id).await?, args.source.json)?;
    if let Some(failure) = &run.failure {
        eprintln!("run {} failed after {} generations: {failure}", run.run_id, run.generations_done);
    }
    Ok(())
}

/// `evoadapt lineage`.
pub(crate) async fn lineage(args: GenomeQuery) -> Result<()> {
    let genomes = args.source.location.open().await?.lineage(genome_id(args.genome)?, args.depth).await?;
    print_genomes(&genomes, args.source.json)
}

/// `evoadapt audit`.
pub(crate) async fn audit(args: RunQuery) -> Result<()> {
    let tainted = args.source.location.open().await?.audit(run_id(args.run)?).await?;
    output::print_audit(args.run, &tainted, args.source.json)
}

/// `evoadapt best`: the adapter the run reports comes first, then the others by training fitness (or
/// all by training fitness with `--by-training`).
pub(crate) async fn best(args: BestQuery) -> Result<()> {
    let mut backend = args.source.location.open().await?;
    let run = backend.run(run_id(args.run)?).await?;
    let mut genomes = backend.best(run.run_id, None, 0, args.limit).await?.0;
    if let (Some(reported), false) = (run.validated_genome_id, args.by_training) {
        genomes.retain(|g| g.genome_id != reported);
        genomes.truncate(args.limit.saturating_sub(1) as usize);
        genomes.insert(0, backend.genome(reported).await?);
    }
    if !args.source.json {
        output::print_reported(&run, args.by_training)?;
    }
    print_genomes(&genomes, args.source.json)
}
