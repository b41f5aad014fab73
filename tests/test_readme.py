"""The README's links and the repository paths it names point at things that exist, and so do those of the
documents it links to (docs/results_*.md, docs/performance.md): every `(#anchor)` and `(file.md#anchor)` at a heading
(GitHub's anchor rule), every relative link and image at a file (relative to the document), and every
`docs/`, `experiments/`, `tests/` or `holonav_jax/` path written out in full (no `{a,b}`, `*` or `<name>`
patterns) at a file or folder of the checkout."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCUMENTS = ["README.md", "docs/results_training.md", "docs/results_evaluation.md", "docs/performance.md"]
# paths the README names as lost on purpose (it says so beside them)
NAMED_AS_MISSING = {"docs/runs/agent3_30M_seed0"}


def _outside_code_blocks(text: str) -> list[str]:
    lines, in_block = [], False
    for line in text.split("\n"):
        if line.startswith("```"):
            in_block = not in_block
        elif not in_block:
            lines.append(line)
    return lines


def github_anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")


def heading_anchors(text: str) -> set[str]:
    anchors, seen = set(), {}
    for line in _outside_code_blocks(text):
        m = re.match(r"^#{1,6} (.*)", line)
        if m:
            slug = github_anchor(m.group(1).strip())
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            anchors.add(f"{slug}-{n}" if n else slug)
    return anchors


def test_the_anchor_rule_on_hand_written_headings():
    assert github_anchor("Status (what works today)") == "status-what-works-today"
    assert github_anchor("The last stage's maps (agents 1, 3, 2026-12-17/18)") == \
        "the-last-stages-maps-agents-1-3-2026-12-1718"
    assert heading_anchors("# A\n## B c\n```\n## not a heading\n```\n## B c\n") == {"a", "b-c", "b-c-1"}


def test_every_link_to_a_heading_points_at_one():
    anchors = {doc: heading_anchors((ROOT / doc).read_text()) for doc in DOCUMENTS}
    assert re.findall(r"\]\(#([^)]+)\)", README), "the README has a contents list"
    broken = []
    for doc in DOCUMENTS:
        for target, anchor in re.findall(r"\]\(([^)#\s]*)#([^)\s]+)\)", (ROOT / doc).read_text()):
            linked = str(((ROOT / doc).parent / target).resolve().relative_to(ROOT)) if target else doc
            if linked not in anchors or anchor not in anchors[linked]:
                broken.append((doc, target, anchor))
    assert broken == []


@pytest.mark.parametrize("doc", DOCUMENTS)
def test_every_relative_link_and_image_exists(doc):
    text = (ROOT / doc).read_text()
    targets = [t for t in re.findall(r"\]\(([^)#]+)\)", text) if not t.startswith(("http://", "https://"))]
    assert targets
    assert [t for t in targets if not ((ROOT / doc).parent / t).exists()] == []


@pytest.mark.parametrize("doc", DOCUMENTS)
def test_every_named_repository_path_exists(doc):
    text = (ROOT / doc).read_text()
    named = re.findall(r"(?<![\w/.])((?:docs|experiments|tests|holonav_jax)/[\w./{},*<>-]+)", text)
    paths = {p.rstrip(".,;:") for p in named}
    concrete = {p for p in paths if not any(c in p for c in "{}*<>")}
    assert len(concrete) >= 5  # the pattern finds the document's paths (each names at least five)
    missing = sorted(p for p in concrete if not (ROOT / p).exists())
    assert set(missing) <= NAMED_AS_MISSING


def test_the_ppo_defaults_the_readme_states_are_the_configs():
    """The "What runs" paragraph's numbers, written from `PPOConfig()`: a changed default without the
    README changed with it (or the other way round) fails here."""
    from holonav_jax.train_config import PPOConfig, TrainConfig

    def short(x: float) -> str:  # 3e-4 as the README writes it
        return f"{x:.0e}".replace("e-0", "e-")

    p = PPOConfig()
    text = " ".join(README.split())  # the paragraph is wrapped
    samples = TrainConfig().num_envs // p.num_minibatches * p.rollout_steps
    for phrase in (f"T = {p.rollout_steps} steps", f"GAE (γ {p.gamma}, λ {p.gae_lambda})",
                   f"{p.epochs} epochs x {p.num_minibatches} minibatches",
                   f"({TrainConfig().num_envs // p.num_minibatches} whole arena sequences, {samples:,} samples each)",
                   f"clipped objective ({p.clip_epsilon})", f"value ({p.value_coef}, on", f"entropy ({p.entropy_coef})",
                   f"global-norm clipping ({p.max_grad_norm})",
                   f"Adam ({short(p.learning_rate)}, ε {short(p.adam_eps)}",
                   f"`ppo.reward_scale` {p.reward_scale}", f"{p.epochs * p.num_minibatches} gradient steps per update"):
        assert phrase in text, phrase
