//! `cargo xtask bench --vs-openfoam`: the same problem C in OpenFOAM's
//! MPPICFoam (Debian package `openfoam`, v1912), for the same number of
//! steps, so that the ratio comes from one run on one machine (issue 7).
//!
//! The case is written from our case file: the box and its cells
//! (`blockMesh`, walls on all six sides), the fluid, gravity and time step,
//! and the very parcels our placement made (`manualInjection` at t = 0 from
//! a positions file, the same particles per parcel and diameter). MPPICFoam
//! has no Snider drag; its Wen–Yu drag is the same law (Schiller–Naumann ×
//! θf^−2.65, Eqs. 29–31 with 0.15). Its explicit packing model takes the
//! same Harris–Crighton stress (θcp, Ps, β, ε); the packing correction, the
//! PIMPLE loop and the solver settings are those of OpenFOAM's own MPPICFoam
//! `column` tutorial, a settling column like problem C. MPPICFoam runs on
//! one core; the time per step is taken from its log, between the end of
//! the first step (which injects the parcels) and the end of the last.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use mppic_core::{CaseFile, Simulation};
use mppic_particles::parcels::RadiusDistribution;
use mppic_particles::StressModel;

/// Where the Debian package keeps the environment MPPICFoam needs.
const FOAM_BASHRC: &str = "/usr/share/openfoam/etc/bashrc";

/// One MPPICFoam run.
pub struct FoamRun {
    /// Steps run.
    pub steps: u64,
    /// Parcels injected.
    pub parcels: usize,
    /// Seconds per step after the first (from the log's ExecutionTime).
    pub seconds_per_step: f64,
    /// The case directory (logs inside).
    pub dir: PathBuf,
}

/// Run `steps` steps of `case` in MPPICFoam, in `dir` (replaced).
pub fn run(case: &CaseFile, steps: u64, dir: &Path) -> Result<FoamRun, String> {
    ensure_installed()?;
    let sim = Simulation::new(case.clone()).map_err(|e| e.to_string())?;
    let text = CaseText::new(case, &sim, steps)?;
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    for (path, body) in text.files() {
        let file = dir.join(path);
        std::fs::create_dir_all(file.parent().expect("a case file has a folder"))
            .map_err(|e| format!("{}: {e}", file.display()))?;
        std::fs::write(&file, body).map_err(|e| format!("{}: {e}", file.display()))?;
    }
    foam(dir, "blockMesh", "blockMesh.log")?;
    let started = Instant::now();
    foam(dir, "MPPICFoam", "MPPICFoam.log")?;
    let wall = started.elapsed().as_secs_f64();
    let log = std::fs::read_to_string(dir.join("MPPICFoam.log")).map_err(|e| e.to_string())?;
    let times: Vec<f64> = log
        .lines()
        .filter_map(|l| l.strip_prefix("ExecutionTime = "))
        .filter_map(|l| l.split_whitespace().next()?.parse().ok())
        .collect();
    if times.len() < steps as usize || steps < 2 {
        return Err(format!(
            "MPPICFoam ran {} of {steps} steps in {wall:.1} s; see {}",
            times.len(),
            dir.join("MPPICFoam.log").display()
        ));
    }
    let (first, last) = (times[0], times[times.len() - 1]);
    Ok(FoamRun {
        steps,
        parcels: sim.parcels().len(),
        seconds_per_step: (last - first) / (times.len() - 1) as f64,
        dir: dir.to_path_buf(),
    })
}

/// MPPICFoam on this machine, or a message saying how to get it. Installs
/// the Debian package when run as root and it is missing.
fn ensure_installed() -> Result<(), String> {
    crate::debian::ensure_package("openfoam", "MPPICFoam", || {
        Path::new(FOAM_BASHRC).exists() && Path::new("/usr/bin/MPPICFoam").exists()
    })
}

/// The longest an OpenFOAM application may run (s) before it is stopped.
const FOAM_TIMEOUT_S: u32 = 900;

/// Run an OpenFOAM application on the case in `dir`, its output to `log`;
/// stopped after [`FOAM_TIMEOUT_S`].
fn foam(dir: &Path, app: &str, log: &str) -> Result<(), String> {
    let out = std::fs::File::create(dir.join(log)).map_err(|e| e.to_string())?;
    let err = out.try_clone().map_err(|e| e.to_string())?;
    let status = Command::new("bash")
        .arg("-c")
        .arg(format!(
            ". {FOAM_BASHRC} >/dev/null 2>&1; exec timeout {FOAM_TIMEOUT_S} {app} -case \"$0\""
        ))
        .arg(dir)
        .stdout(out)
        .stderr(err)
        .status()
        .map_err(|e| format!("{app}: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!(
            "{app} failed ({status}); see {}",
            dir.join(log).display()
        ))
    }
}

/// The text of every file of the OpenFOAM case.
struct CaseText {
    files: Vec<(&'static str, String)>,
}

impl CaseText {
    fn new(case: &CaseFile, sim: &Simulation, steps: u64) -> Result<Self, String> {
        let unsupported = |what: &str| {
            Err(format!(
                "--vs-openfoam writes closed boxes of one single-size species with \
                 Harris–Crighton stress (problem C); this case has {what}"
            ))
        };
        if !case.boundaries.is_empty() || !case.injection.is_empty() {
            return unsupported("boundary patches or injection");
        }
        let [species] = case.species.as_slice() else {
            return unsupported("several species");
        };
        let RadiusDistribution::Single { radius } = species.radius else {
            return unsupported("a radius distribution");
        };
        let Some(StressModel::HarrisCrighton(stress)) = case.stress.as_ref().map(|s| s.model)
        else {
            return unsupported("no Harris–Crighton stress");
        };
        let parcels = sim.parcels();
        let per_parcel = parcels.count.first().copied().unwrap_or(1.0);
        if parcels.count.iter().any(|&n| n != per_parcel) {
            return unsupported("parcels of different particle counts");
        }
        let [lx, ly, lz] = case.domain.size;
        let [ox, oy, oz] = case.domain.origin;
        let [nx, ny, nz] = case.domain.cells;
        let [gx, gy, gz] = case.gravity;
        let dt = sim.dt();
        // MPPICFoam v1912's `rebound` with e = 0 (our walls) traps parcels
        // on the floor in an endless tracking loop: problem C's step 6 had
        // not ended after 10 minutes. Its own column tutorial rebounds
        // elastically, and so does this case; over 50 steps from rest the
        // walls are a sliver of the work either way.
        let e = 1.0;
        let mu_t = 1.0 - case.walls.tangential_retention;
        let header = |class: &str, object: &str| {
            format!(
                "FoamFile\n{{\n    version 2.0;\n    format ascii;\n    class {class};\n    object {object};\n}}\n"
            )
        };
        let mut positions = header("vectorField", "kinematicCloudPositions");
        positions.push_str("(\n");
        for x in &parcels.position {
            let _ = writeln!(positions, "({:.9e} {:.9e} {:.9e})", x.x, x.y, x.z);
        }
        positions.push_str(")\n");
        let files = vec![
            (
                "system/blockMeshDict",
                header("dictionary", "blockMeshDict")
                    + &format!(
                        "scale 1;\nvertices\n(\n    ({ox} {oy} {oz})\n    ({x1} {oy} {oz})\n    ({x1} {y1} {oz})\n    ({ox} {y1} {oz})\n    ({ox} {oy} {z1})\n    ({x1} {oy} {z1})\n    ({x1} {y1} {z1})\n    ({ox} {y1} {z1})\n);\nblocks\n(\n    hex (0 1 2 3 4 5 6 7) ({nx} {ny} {nz}) simpleGrading (1 1 1)\n);\nedges ();\nboundary\n(\n    walls\n    {{\n        type wall;\n        faces\n        (\n            (0 3 2 1) (4 5 6 7) (0 1 5 4) (1 2 6 5) (2 3 7 6) (3 0 4 7)\n        );\n    }}\n);\n",
                        x1 = ox + lx,
                        y1 = oy + ly,
                        z1 = oz + lz
                    ),
            ),
            (
                "system/controlDict",
                header("dictionary", "controlDict")
                    + &format!(
                        "application MPPICFoam;\nstartFrom startTime;\nstartTime 0;\nstopAt endTime;\nendTime {end:e};\ndeltaT {dt:e};\nwriteControl timeStep;\nwriteInterval {write};\npurgeWrite 0;\nwriteFormat binary;\nwritePrecision 8;\nwriteCompression off;\ntimeFormat general;\ntimePrecision 8;\nrunTimeModifiable no;\n",
                        end = dt * steps as f64,
                        write = steps + 1
                    ),
            ),
            (
                "system/fvSchemes",
                header("dictionary", "fvSchemes")
                    + "ddtSchemes { default Euler; }\nd2dt2Schemes { default Euler; }\ngradSchemes { default Gauss linear; }\ndivSchemes\n{\n    default none;\n    div(alphaPhi.air,U.air) Gauss linearUpwindV unlimited;\n    div(((alpha.air*nuEff.air)*dev2(T(grad(U.air))))) Gauss linear;\n    div(phiGByA,kinematicCloud:alpha) Gauss linear;\n}\nlaplacianSchemes { default Gauss linear corrected; }\ninterpolationSchemes { default linear; }\nsnGradSchemes { default corrected; }\n",
            ),
            (
                "system/fvSolution",
                header("dictionary", "fvSolution")
                    + "solvers\n{\n    p { solver GAMG; tolerance 1e-6; relTol 0.01; smoother GaussSeidel; }\n    pFinal { $p; relTol 0; }\n    U.air { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-5; relTol 0.1; }\n    U.airFinal { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-5; relTol 0; }\n    kinematicCloud:alpha { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-6; relTol 0; }\n}\nPIMPLE\n{\n    nOuterCorrectors 1;\n    nCorrectors 2;\n    momentumPredictor yes;\n    nNonOrthogonalCorrectors 0;\n    pRefCell 0;\n    pRefValue 0;\n}\nrelaxationFactors {}\n",
            ),
            (
                "constant/g",
                header("uniformDimensionedVectorField", "g")
                    + &format!("dimensions [0 1 -2 0 0 0 0];\nvalue ({gx} {gy} {gz});\n"),
            ),
            (
                "constant/transportProperties",
                header("dictionary", "transportProperties")
                    + &format!(
                        "continuousPhase air;\nrho.air {rho};\ntransportModel Newtonian;\nnu {nu:e};\n",
                        rho = case.fluid.density,
                        nu = case.fluid.viscosity / case.fluid.density
                    ),
            ),
            (
                "constant/turbulenceProperties.air",
                header("dictionary", "turbulenceProperties.air") + "simulationType laminar;\n",
            ),
            (
                "constant/kinematicCloudProperties",
                header("dictionary", "kinematicCloudProperties")
                    + &format!(
                        "solution\n{{\n    active true;\n    coupled true;\n    transient yes;\n    cellValueSourceCorrection off;\n    interpolationSchemes {{ rho.air cell; U.air cellPoint; mu.air cell; }}\n    averagingMethod dual;\n    integrationSchemes {{ U Euler; }}\n    sourceTerms {{ schemes {{ U semiImplicit 1; }} }}\n}}\nconstantProperties\n{{\n    rho0 {rho_p};\n    alphaMax 0.9;\n}}\nsubModels\n{{\n    particleForces\n    {{\n        WenYuDrag {{ alphac alpha.air; }}\n        gravity;\n    }}\n    injectionModels\n    {{\n        model1\n        {{\n            type manualInjection;\n            massTotal 0;\n            parcelBasisType fixed;\n            nParticle {per_parcel:e};\n            SOI 0;\n            positionsFile \"kinematicCloudPositions\";\n            U0 (0 0 0);\n            sizeDistribution {{ type fixedValue; fixedValueDistribution {{ value {diameter:e}; }} }}\n        }}\n    }}\n    dispersionModel none;\n    patchInteractionModel localInteraction;\n    localInteractionCoeffs {{ patches ( walls {{ type rebound; e {e}; mu {mu_t}; }} ); }}\n    heatTransferModel none;\n    surfaceFilmModel none;\n    packingModel explicit;\n    explicitCoeffs\n    {{\n        particleStressModel\n        {{\n            type HarrisCrighton;\n            alphaPacked {cp};\n            pSolid {ps};\n            beta {beta};\n            eps {eps:e};\n        }}\n        correctionLimitingMethod {{ type absolute; e 0.9; }}\n    }}\n    dampingModel none;\n    isotropyModel none;\n    stochasticCollisionModel none;\n    radiation off;\n}}\ncloudFunctions {{}}\n",
                        rho_p = species.density,
                        diameter = 2.0 * radius,
                        cp = stress.close_pack,
                        ps = stress.solid_pressure,
                        beta = stress.exponent,
                        eps = stress.epsilon
                    ),
            ),
            ("constant/kinematicCloudPositions", positions),
            (
                "0/U.air",
                header("volVectorField", "U.air")
                    + "dimensions [0 1 -1 0 0 0 0];\ninternalField uniform (0 0 0);\nboundaryField { walls { type noSlip; } }\n",
            ),
            (
                "0/p",
                header("volScalarField", "p")
                    + "dimensions [0 2 -2 0 0 0 0];\ninternalField uniform 0;\nboundaryField { walls { type fixedFluxPressure; value uniform 0; } }\n",
            ),
        ];
        Ok(Self { files })
    }

    fn files(&self) -> impl Iterator<Item = (&'static str, &String)> {
        self.files.iter().map(|(p, b)| (*p, b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::load;

    fn file<'a>(text: &'a CaseText, path: &str) -> &'a str {
        text.files().find(|(p, _)| *p == path).expect(path).1
    }

    #[test]
    fn problem_c_is_written_from_the_case_file() {
        let case = load("gravity-settling.ron");
        let sim = Simulation::new(case.clone()).unwrap();
        let text = CaseText::new(&case, &sim, 50).unwrap();
        let cloud = file(&text, "constant/kinematicCloudProperties");
        // 600 µm diameter, 93.51 particles per parcel, ρp 2500, the
        // stress of the case file (θcp 0.6, Ps 10, β 2, ε 1e-7).
        for needle in [
            "value 6e-4;",
            "rho0 2500;",
            "nParticle 9.351",
            "alphaPacked 0.6;",
            "pSolid 10;",
            "beta 2;",
            "eps 1e-7;",
            "packingModel explicit;",
            "WenYuDrag",
        ] {
            assert!(cloud.contains(needle), "{needle} missing:\n{cloud}");
        }
        let mesh = file(&text, "system/blockMeshDict");
        assert!(mesh.contains("(15 15 40)"), "{mesh}");
        assert!(mesh.contains("(0.138 0.138 0.3)"), "{mesh}");
        let control = file(&text, "system/controlDict");
        assert!(
            control.contains("deltaT 2e-3;") && control.contains("endTime 1e-1;"),
            "{control}"
        );
        let transport = file(&text, "constant/transportProperties");
        assert!(transport.contains("rho.air 1.093;"), "{transport}");
        // Every parcel, one line each.
        let positions = file(&text, "constant/kinematicCloudPositions");
        assert_eq!(
            positions
                .lines()
                .filter(|l| l.starts_with('(') && l.len() > 2)
                .count(),
            162_057
        );
    }

    #[test]
    fn cases_it_cannot_write_are_refused() {
        let case = load("particle-jet.ron");
        let sim = Simulation::new(case.clone()).unwrap();
        let err = CaseText::new(&case, &sim, 10).err().expect("refused");
        assert!(err.contains("boundary patches or injection"), "{err}");
    }
}
