"""Resolution of ``au:*``, ``emotion:*`` and ``viseme:*`` channels to muscles and jaw.

:class:`TableResolver` is the default resolver :func:`~.script.compile_script` uses. It is
built from an AU -> muscle table (normally the FACS helper's, ``lw_usd.face.facs``), an
emotion -> AU table and the viseme data of :mod:`.speech`:

* ``au:<n>`` of intensity ``x``: each recipe entry ``muscle: w`` adds ``x * w`` to the muscle
  (a base name means both sides; ``au:<n>:L`` keeps only the ``_L`` muscles), ``jaw: deg``
  adds ``x * deg`` degrees;
* ``emotion:<e>[:upper|:lower]``: the emotion's AUs at ``x * intensity``; ``:upper`` keeps
  only upper-face muscles (:data:`~.channels.UPPER_FACE_BASES`), ``:lower`` the others and
  the jaw;
* ``viseme:<v>``: ``x`` times the viseme's articulatory targets, through the speech
  articulation table.

Contributions add; activations are clipped to [0, 1].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from lw_usd.anim.channels import MUSCLE_NAMES, UPPER_FACE_BASES, VISEMES, parse_channel
from lw_usd.anim.emotion import DEFAULT_EMOTION_AUS
from lw_usd.errors import AnimationError

__all__ = ["TableResolver", "make_resolver"]

_BASE = {m: m.rsplit("_", 1)[0] for m in MUSCLE_NAMES}


def _normalise_au_table(table: Mapping) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for au, recipe in table.items():
        key = str(au).upper().removeprefix("AU")
        entries: dict[str, float] = {}
        for name, w in recipe.items():
            if name == "jaw":
                entries["jaw"] = float(w)
            elif name in MUSCLE_NAMES:
                entries[name] = entries.get(name, 0.0) + float(w)
            elif f"{name}_L" in MUSCLE_NAMES:
                for s in ("_L", "_R"):
                    entries[name + s] = entries.get(name + s, 0.0) + float(w)
            else:
                raise AnimationError(f"AU table: AU {key}: expected muscle names or 'jaw', "
                                     f"got {name!r}")
        out[key] = entries
    return out


@dataclass(frozen=True)
class TableResolver:
    """Callable ``resolver(channels) -> (muscles, jaw)`` built from tables.

    Parameters
    ----------
    au_table : dict AU -> {muscle name or base or "jaw": weight}
    emotion_table : dict emotion -> {AU ("12" or "12:R"): intensity}
    """

    au_table: dict = field(repr=False)
    emotion_table: dict = field(repr=False)

    def _add_au(self, acc: dict, jaw: list, au: str, side: str | None, x: np.ndarray,
                region: str | None = None) -> None:
        recipe = self.au_table.get(au)
        if recipe is None:
            raise AnimationError(f"channel 'au:{au}': expected an AU of the table "
                                 f"({', '.join(sorted(self.au_table, key=int))}), got {au}")
        for m, w in recipe.items():
            if m == "jaw":
                if region != "upper":
                    jaw[0] = jaw[0] + w * x
                continue
            if side is not None and not m.endswith("_" + side):
                continue
            upper = _BASE[m] in UPPER_FACE_BASES
            if (region == "upper" and not upper) or (region == "lower" and upper):
                continue
            acc[m] = acc.get(m, 0.0) + w * x

    def __call__(self, channels: Mapping[str, np.ndarray]
                 ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Resolve channels.

        Parameters
        ----------
        channels : mapping channel -> (f,) float64 (``au:*``, ``emotion:*``, ``viseme:*``)

        Returns
        -------
        muscles : dict muscle name -> (f,) float64 in [0, 1]
        jaw : (f,) float64, degrees
        """
        from lw_usd.anim.speech import articulation_to_muscles, load_viseme_data

        if not channels:
            return {}, np.zeros(0)
        f = len(next(iter(channels.values())))
        acc: dict[str, np.ndarray] = {}
        jaw = [np.zeros(f)]
        for ch, val in channels.items():
            x = np.asarray(val, np.float64)
            c = parse_channel(ch)
            if c.kind == "au":
                self._add_au(acc, jaw, c.name, c.side, x)
            elif c.kind == "emotion":
                aus = self.emotion_table.get(c.name)
                if aus is None:
                    raise AnimationError(f"channel {ch!r}: expected an emotion of the table "
                                         f"({', '.join(self.emotion_table)}), got {c.name!r}")
                for au, k in aus.items():
                    num, _, side = str(au).partition(":")
                    self._add_au(acc, jaw, num, side or None, x * k, c.region)
            elif c.kind == "viseme":
                tgt = load_viseme_data()["target_array"][VISEMES.index(c.name)]
                ms, j = articulation_to_muscles(x[:, None] * tgt[None, :])
                for m, v in ms.items():
                    acc[m] = acc.get(m, 0.0) + v
                jaw[0] = jaw[0] + j
            else:
                raise AnimationError(f"resolver: expected au/emotion/viseme channels, got {ch!r}")
        return {m: np.clip(v, 0.0, 1.0) for m, v in acc.items()}, jaw[0]


def make_resolver(au_table: Mapping | None = None, *, emotion_table: Mapping | None = None
                  ) -> TableResolver:
    """A :class:`TableResolver`.

    Parameters
    ----------
    au_table : mapping AU (int or str, "AU12" accepted) -> {muscle: weight}, optional
        The FACS table; default the shipped, editable one (``lw_usd/face/data/facs.json``,
        :func:`lw_usd.face.facs.au_table`).
    emotion_table : mapping emotion -> {AU: intensity}, optional
        Default :data:`~lw_usd.anim.emotion.DEFAULT_EMOTION_AUS`.
    """
    if au_table is None:
        from lw_usd.face.facs import au_table as shipped_au_table

        au_table = shipped_au_table()
    aus = _normalise_au_table(au_table)
    emos = {str(k): dict(v) for k, v in (emotion_table or DEFAULT_EMOTION_AUS).items()}
    return TableResolver(aus, emos)
