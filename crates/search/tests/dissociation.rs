//! Which displaced trials the dissociation check rejects before relaxation:
//! `dissociation = "bonds"` (a broken bond, or a new contact unless
//! `new_contacts = "relax"`) against `"fragments"` (only a molecule that fell
//! apart, the rule of the seed paper's code), on cyclohexane with scripted trials.

use std::sync::atomic::AtomicBool;

use atoms::Structure;
use curvhop_search::moves::{MoveError, Trial, TrialMove};
use curvhop_search::{
    Acceptance, BasinSettings, Dissociation, NewContacts, Observer, ObserverError, Search,
    SearchError, StepRecord,
};
use minima::classify::Molecules;
use minima::store::DuplicateOptions;
use potentials::Valence;
use rand::Rng;

fn cyclohexane() -> Structure {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/cyclohexane.extxyz");
    match atoms::io::read_first(&path) {
        Ok(s) => s,
        Err(e) => panic!("{}: {e}", path.display()),
    }
}

fn distance(s: &Structure, i: usize, j: usize) -> f64 {
    (0..3)
        .map(|k| (s.positions[i][k] - s.positions[j][k]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Hands out the given trials in turn, whatever the current structure.
struct Scripted(Vec<Structure>);

impl TrialMove for Scripted {
    fn name(&self) -> &str {
        "scripted"
    }

    fn propose(&mut self, current: &Structure, _: &mut dyn Rng) -> Result<Trial, MoveError> {
        let structure = self.0.remove(0);
        let displacement = structure
            .positions
            .iter()
            .zip(&current.positions)
            .map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2]])
            .collect();
        Ok(Trial {
            structure,
            displacement,
            draws: 1,
            shortened: None,
        })
    }
}

/// Three trials from cyclohexane: (a) one ring C–C bond stretched open (a
/// broken bond, the molecule still one piece), (b) a hydrogen pulled away (a
/// fragment), (c) two hydrogens of different carbons pushed together (a new
/// H–H contact, no bond broken).
fn trials(start: &Structure) -> Vec<Structure> {
    let carbons: Vec<usize> = (0..start.len())
        .filter(|&i| start.numbers[i] == 6)
        .collect();
    let hydrogens: Vec<usize> = (0..start.len())
        .filter(|&i| start.numbers[i] == 1)
        .collect();
    // (a) the ring opened: move one carbon's neighbour pair apart along their bond.
    let (c0, c1) = carbons
        .iter()
        .flat_map(|&a| carbons.iter().map(move |&b| (a, b)))
        .find(|&(a, b)| a < b && distance(start, a, b) < 1.7)
        .unwrap_or((carbons[0], carbons[1]));
    let mut opened = start.clone();
    let axis: [f64; 3] = std::array::from_fn(|k| {
        (start.positions[c1][k] - start.positions[c0][k]) / distance(start, c0, c1)
    });
    for k in 0..3 {
        opened.positions[c1][k] += 1.0 * axis[k];
    }
    // Its hydrogens follow, so that only the ring bond (and no C–H) breaks.
    for &h in &hydrogens {
        if distance(start, h, c1) < 1.3 {
            for k in 0..3 {
                opened.positions[h][k] += 1.0 * axis[k];
            }
        }
    }
    // (b) one hydrogen 5 Å out.
    let mut torn = start.clone();
    let h = hydrogens[0];
    let Some(&owner) = carbons.iter().find(|&&c| distance(start, c, h) < 1.3) else {
        panic!("hydrogen {h} without a carbon");
    };
    for k in 0..3 {
        torn.positions[h][k] +=
            5.0 * (start.positions[h][k] - start.positions[owner][k]) / distance(start, owner, h);
    }
    // (c) the two hydrogens of different carbons nearest each other, moved to 0.9 Å apart.
    let (h1, h2) = hydrogens
        .iter()
        .flat_map(|&a| hydrogens.iter().map(move |&b| (a, b)))
        .filter(|&(a, b)| a < b)
        .filter(|&(a, b)| {
            carbons
                .iter()
                .all(|&c| !(distance(start, c, a) < 1.3 && distance(start, c, b) < 1.3))
        })
        .min_by(|x, y| distance(start, x.0, x.1).total_cmp(&distance(start, y.0, y.1)))
        .unwrap_or((hydrogens[0], hydrogens[1]));
    let mut contact = start.clone();
    let d = distance(start, h1, h2);
    let shift = 0.5 * (d - 0.9) / d;
    for k in 0..3 {
        let delta = start.positions[h2][k] - start.positions[h1][k];
        contact.positions[h1][k] += shift * delta;
        contact.positions[h2][k] -= shift * delta;
    }
    vec![opened, torn, contact]
}

/// Keeps whether each step's trial was rejected before relaxation.
#[derive(Default)]
struct Rejections(Vec<bool>);

impl Observer for Rejections {
    fn step(&mut self, record: &StepRecord, _: &Search<'_>) -> Result<(), ObserverError> {
        if record.step > 0 {
            self.0.push(record.rejected_before_relax);
        }
        Ok(())
    }
}

/// Which of the three trials were rejected before relaxation.
fn rejected(
    dissociation: Dissociation,
    new_contacts: NewContacts,
) -> Result<Vec<bool>, SearchError> {
    let start = cyclohexane();
    let potential = match Valence::new(&start) {
        Ok(p) => p,
        Err(e) => panic!("valence model: {e}"),
    };
    let settings = BasinSettings {
        steps: 3,
        kt: 0.025,
        acceptance: Acceptance::Lowest,
        walkers: 1,
        dissociation_check: true,
        accept_dissociated: false,
        new_contacts,
        dissociation,
        seed: 1,
    };
    let mut search = Search::new(
        &potential,
        start.clone(),
        curvhop_search::config::relax_defaults(),
        Molecules::detect(&start, 0.5)?,
        DuplicateOptions::default(),
        settings,
        serde_json::Value::Null,
    )?;
    let mut movers: Vec<Box<dyn TrialMove>> = vec![Box::new(Scripted(trials(&start)))];
    let mut rejections = Rejections::default();
    search.run(&mut movers, &mut [&mut rejections], &AtomicBool::new(false))?;
    Ok(rejections.0)
}

#[test]
fn bonds_rejects_a_broken_bond_and_fragments_only_a_molecule_that_fell_apart()
-> Result<(), SearchError> {
    // The trials are what they say: (a) one broken bond, one piece; (b) two
    // pieces; (c) new contacts only.
    let start = cyclohexane();
    let molecules = Molecules::detect(&start, 0.5)?;
    let [opened, torn, contact] = &trials(&start)[..] else {
        panic!("three trials");
    };
    let c = molecules.classify(opened)?;
    assert_eq!(
        (c.broken.len(), c.formed.len(), c.fragments.len()),
        (1, 0, 1)
    );
    let c = molecules.classify(torn)?;
    assert_eq!((c.broken.len(), c.fragments.len()), (1, 2));
    let c = molecules.classify(contact)?;
    assert!(c.broken.is_empty() && !c.formed.is_empty() && c.fragments.len() == 1);

    assert_eq!(
        rejected(Dissociation::Bonds, NewContacts::Reject)?,
        [true, true, true]
    );
    assert_eq!(
        rejected(Dissociation::Bonds, NewContacts::Relax)?,
        [true, true, false]
    );
    assert_eq!(
        rejected(Dissociation::Fragments, NewContacts::Reject)?,
        [false, true, false]
    );
    assert_eq!(
        rejected(Dissociation::Fragments, NewContacts::Relax)?,
        [false, true, false]
    );
    Ok(())
}
