//! What a search strategy costs the coordinator per generation: telling it the evaluated generation and
//! asking for the next (`strategy::next_generation`), at the sizes `evoadapt reproduce` compares them (the
//! paper's population of 50 for the GA, random search and NSGA-II, λ = 10 for CMA-ES, NP = 25 for DE and
//! JADE), and for NSGA-II also ranking a finished generation (`strategy::fronts`, which its verification,
//! validation and stored fronts use).
//!
//! Run with `cargo bench -p evoadapt-coordinator --bench strategy`. Figures are in `docs/PERFORMANCE.md`.

use criterion::{Criterion, criterion_group, criterion_main};
use evoadapt_coordinator::ga::Parent;
use evoadapt_coordinator::model::{GenomeId, RunId};
use evoadapt_coordinator::strategy::{first_generation, fronts, next_generation};
use evoadapt_coordinator::{CampaignSpec, GaConfig, StrategyConfig};
use std::hint::black_box;

fn strategies(c: &mut Criterion) {
    for (name, population) in [("ga", 50), ("random", 50), ("cmaes", 11), ("de", 26), ("jade", 26), ("nsga2", 50)] {
        let spec = CampaignSpec {
            seeds: vec![1],
            ga: GaConfig { population, ..GaConfig::default() },
            strategy: StrategyConfig::named(name).expect("known"),
            ..CampaignSpec::default()
        };
        let config = spec.expand().expect("valid").remove(0);
        // A generation a few steps in, told a smooth landscape's fitnesses (and, for NSGA-II, two
        // conflicting objectives: gene 0 against its product with gene 1).
        let mut asked = first_generation(&config);
        let evaluated = |asked: &evoadapt_coordinator::strategy::Asked, generation: u32| -> Vec<Parent> {
            asked
                .offspring
                .iter()
                .enumerate()
                .map(|(i, o)| {
                    let genes = o.genome.to_array();
                    let fitness = genes.iter().map(|g| -(g - 1.0) * (g - 1.0)).sum();
                    Parent {
                        id: GenomeId::new(RunId(1), generation, i as u32),
                        genome: o.genome,
                        fitness,
                        means: [fitness, genes[0], genes[0] * genes[1], 0.0, 0.0, 0.0],
                        aborted: 0.0,
                    }
                })
                .collect()
        };
        for generation in 1..5 {
            let previous = evaluated(&asked, generation - 1);
            asked = next_generation(&config, generation, &previous, &asked.state).expect("next");
        }
        let previous = evaluated(&asked, 4);
        c.bench_function(&format!("next_generation/{name}/population_{population}"), |b| {
            b.iter(|| {
                next_generation(black_box(&config), 5, black_box(&previous), black_box(&asked.state)).expect("next")
            })
        });
        c.bench_function(&format!("store_state/{name}"), |b| b.iter(|| black_box(&asked.state).to_stored()));
        if name == "nsga2" {
            c.bench_function("fronts/nsga2/population_50", |b| {
                b.iter(|| fronts(black_box(&config), black_box(&previous)))
            });
        }
    }
}

criterion_group!(benches, strategies);
criterion_main!(benches);
