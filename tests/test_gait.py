"""Fourier representation, generator training and the jittable reference (synthetic test corpus)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_biped.gait import conventions, fourier, generator, reference
from mjx_biped.gait.cycles import GaitCorpus

PHASE = np.arange(32) / 32


def make_corpus(n_subjects=8, cycles_per_subject=12, seed=0) -> GaitCorpus:
    """Test-only corpus: cycles whose amplitude and period depend smoothly on speed (labelled synthetic)."""
    rng = np.random.default_rng(seed)
    n = n_subjects * cycles_per_subject
    speed = rng.uniform(0.4, 2.0, n)
    legs = np.repeat(rng.uniform(0.8, 1.0, (n_subjects, 1)) + rng.uniform(-0.01, 0.01, (n_subjects, 2)),
                     cycles_per_subject, axis=0)
    shift = np.array([0, 0.1, 0.2, 0.5, 0.6, 0.7])
    amp = np.array([0.4, 0.6, 0.2, 0.4, 0.6, 0.2])
    cycles = amp * (0.6 + 0.3 * speed[:, None, None]) * np.sin(2 * np.pi * (PHASE[None, :, None] + shift))
    cycles += 0.15 * np.sin(4 * np.pi * (PHASE[None, :, None] + shift)) + rng.normal(0, 0.01, cycles.shape)
    return GaitCorpus(cycles_rad=cycles.astype(np.float32), period_s=1.2 * np.sqrt(legs.mean(1)) / speed ** 0.4,
                      speed_mps=speed, leg_length_m=legs,
                      subject=np.repeat([f"t{i}" for i in range(n_subjects)], cycles_per_subject),
                      trial=np.arange(n).astype(str), metadata={"source": "unit test", "synthetic": True})


@pytest.fixture(scope="module")
def trained():
    corpus = make_corpus()
    train, val = generator.split_by_subject(corpus, 0.25, 0)
    cfg = generator.GeneratorConfig(width=64, max_epochs=150, patience_epochs=1000, batch_size=16,
                                    learning_rate=3e-3, epochs_per_call=50)
    res = generator.train_models(cfg, train, val, [3e-3], [0], progress=False)
    gen = reference.Generator(jax.tree.map(jnp.asarray, res.params[0]), res.stats, cfg, {"test": True})
    return gen, res


def test_fft_round_trip_matches_numpy():
    x = np.random.default_rng(1).normal(size=(5, 32, 6))
    coeffs = fourier.encode(x)
    np.testing.assert_allclose(coeffs, np.fft.rfft(np.swapaxes(x, 1, 2), axis=-1), atol=1e-12)
    feats = fourier.to_features(jnp.asarray(coeffs))
    assert feats.shape == (5, 204)
    re, im = fourier.from_features(feats)
    np.testing.assert_allclose(fourier.decode(re, im), x, atol=1e-5)
    with pytest.raises(ValueError, match="32, 6"):
        fourier.encode(np.zeros((32, 5)))


def test_interpolant_hits_samples_is_periodic_and_derivative_is_analytic():
    x = np.random.default_rng(2).normal(size=(32, 6)).astype(np.float32)
    c = fourier.encode(x)
    re, im = jnp.asarray(np.real(c), jnp.float32), jnp.asarray(np.imag(c), jnp.float32)
    q, _ = fourier.evaluate(re, im, jnp.asarray(PHASE, jnp.float32))
    np.testing.assert_allclose(q, x, atol=1e-4)
    phases = jnp.linspace(-0.3, 1.3, 57)
    qa, _ = fourier.evaluate(re, im, phases)
    qb, _ = fourier.evaluate(re, im, phases + 1.0)
    np.testing.assert_allclose(qa, qb, atol=1e-3)
    # derivative against central differences of the interpolant, in float64 through numpy's own formula
    h = 1e-4
    ph = np.linspace(0, 1, 13)
    q_hi, _ = fourier.evaluate(re, im, jnp.asarray(ph + h, jnp.float32))
    q_lo, _ = fourier.evaluate(re, im, jnp.asarray(ph - h, jnp.float32))
    _, dq = fourier.evaluate(re, im, jnp.asarray(ph, jnp.float32))
    fd = (np.asarray(q_hi, np.float64) - np.asarray(q_lo, np.float64)) / (2 * h)
    np.testing.assert_allclose(dq, fd, rtol=0.03, atol=0.5)


def test_conventions_mapping():
    robot = conventions.clinical_to_robot_rad(30.0, 60.0, 10.0, pelvis_tilt_deg=11.0)
    np.testing.assert_allclose(robot, np.deg2rad([19.0, -60.0, 10.0]))
    np.testing.assert_allclose(conventions.robot_to_clinical_deg(robot), [19.0, 60.0, 10.0])


def test_corpus_validation_and_round_trip(tmp_path):
    corpus = make_corpus(2, 3)
    path = corpus.save(tmp_path / "c.npz")
    back = GaitCorpus.load(path)
    np.testing.assert_allclose(back.cycles_rad, corpus.cycles_rad)
    assert back.metadata["synthetic"] is True
    with pytest.raises(ValueError, match="cycles_rad has shape"):
        GaitCorpus(corpus.cycles_rad[:, :10], corpus.period_s, corpus.speed_mps, corpus.leg_length_m,
                   corpus.subject, corpus.trial, corpus.metadata)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        GaitCorpus.load(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not a gait corpus"):
        GaitCorpus.load(tmp_path / "bad.npz")


def test_generator_loss_falls_and_beats_mean_cycle(trained):
    gen, res = trained
    val = res.history["val_loss"][:, 0]
    assert val[-1] < 0.3 * val[0]
    corpus = make_corpus()
    q, period = reference.cycle(gen, corpus.speed_mps, corpus.leg_length_m)
    err = np.sqrt(np.mean((np.asarray(q) - corpus.cycles_rad) ** 2))
    err_mean_cycle = np.sqrt(np.mean((corpus.cycles_rad.mean(0) - corpus.cycles_rad) ** 2))
    assert err < 0.5 * err_mean_cycle
    np.testing.assert_allclose(period, corpus.period_s, rtol=0.1)


def test_split_is_by_subject():
    corpus = make_corpus()
    a, b = generator.split_by_subject(corpus, 0.25, 3)
    assert not set(a.subjects) & set(b.subjects)
    assert len(a) + len(b) == len(corpus)


def test_reference_jit_vmap_1024_and_velocity_is_time_derivative(trained, tmp_path):
    gen, _ = trained
    gen = reference.Generator.load(gen.save(tmp_path / "g.msgpack"))
    n = 1024
    speed = jnp.linspace(0.2, 2.2, n)
    legs = jnp.full((n, 2), 0.94)
    phase = jnp.linspace(0, 1, n, endpoint=False)
    ref = jax.jit(jax.vmap(reference.reference, in_axes=(None, 0, 0, 0)))
    q, qdot = ref(gen, speed, legs, phase)
    assert q.shape == (n, 6) and qdot.shape == (n, 6) and bool(jnp.all(jnp.isfinite(q)))
    # qdot is d q / d t when the phase advances at the period of the speed
    period = jax.vmap(reference.period_s, in_axes=(None, 0, 0))(gen, speed, legs)
    dt = 1e-3
    q2, _ = ref(gen, speed, legs, reference.advance_phase(phase, period, dt))
    q0, _ = ref(gen, speed, legs, reference.advance_phase(phase, period, -dt))
    np.testing.assert_allclose(qdot, (q2 - q0) / (2 * dt), rtol=0.05, atol=0.05)
    # continuity across the cycle boundary
    qa, _ = reference.reference(gen, 1.0, jnp.array([0.94, 0.94]), 0.9999)
    qb, _ = reference.reference(gen, 1.0, jnp.array([0.94, 0.94]), 0.0)
    np.testing.assert_allclose(qa, qb, atol=2e-3)
