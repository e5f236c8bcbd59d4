"""Sessions with people as a study's data: which study a session belongs to, which sessions
can be scored, their scores, and their export.

Every session file of a folder is exactly one of:

- **scored**: every query answered and the participant's own preference stated;
- **incomplete**: the participant stopped before that (kept, never scored);
- **experimenter**: a session opened with ``?experimenter=1`` (excluded unless asked for);
- **refused**: a file the page could not have written for this study, with one line naming
  the file and the key.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..core.artifacts import folder_snapshot_hash
from ..core.config import NOT_STUDY_KEYS, STUDY_SECTIONS
from ..core.errors import ArtifactError
from ..data.posterior import sequence_log_posterior, session_map
from .files import ANSWER_CODES, Session, session_from_bytes


def study_sha256(config) -> str:
    """The identity of the study a session belongs to: a hash of what defines its data
    (:data:`STUDY_SECTIONS`), so that retraining, rescheduling or another list of models keeps
    its sessions, and a change of the users' model or the split does not."""
    parts = {}
    for name in STUDY_SECTIONS:
        section = config.section(name) if name != "seed" else config.seed
        for key in NOT_STUDY_KEYS.get(name, ()):
            section.pop(key, None)
        parts[name] = section
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


# What the format 1 pages wrote as ``config_sha256``: SHA-256 of the repr of the whole config as
# that version's code loaded it, which every later field of the config changes, so today's code
# cannot recompute it. Per such hash: the config it was made from and that config's study hash as
# study_sha256 gives it (the sections of STUDY_SECTIONS as that version read them). Computed with
# the code of every commit whose page wrote format 1 (35b9279 to ceaf953, the first and last
# commit of each hash beside it), each loading its own configs/*.yaml.
FORMAT1_STUDIES: dict[str, tuple[str, str]] = {
    "3f2d5b672ae4998a2e3ce6c288b2df1ffd40adabcc984dfe78cf77e7e7d1119d": ("ablation_pairs", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # 35b9279..70f2f14
    "846ee8d0abc609717ddd304b35305f06226f7b1a444e1933ed9592ed755d056b": ("ablation_pairs", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # fe06ec2..65c45a0
    "09b8f516153aa503ff140babd60fa6d7a6a90b9e402a099620806b019138f7a7": ("ablation_pairs", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # dde941c..ceaf953
    "a87a744df00dbc2551167950f1c10994c050c6571afcd1d7f49a08ac71827035": ("default", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # 35b9279..70f2f14
    "be463a9c0edd20c84afa8b7addaa428bede2020ba29e04c6ec19aca8a494147d": ("default", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # fe06ec2..65c45a0
    "ae9d33e111c178c8762718baf202f60a069b71403fcfe2deab4154a56b0f2397": ("default", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # dde941c..ceaf953
    "b4a96bdcaad581ac442fed8368f5d33d9a98574b3c2b4489ccf9e5fbe4273a3e": ("paper", "70a40ff74ca56c344986d6433ba2383d9e28c0a89fb1c5e8487d64386854d2af"),  # 35b9279..70f2f14
    "e12ca85f718be75983aa4ba03cb81e6eb2e5ed439cd3760503b46987ded04f95": ("paper", "70a40ff74ca56c344986d6433ba2383d9e28c0a89fb1c5e8487d64386854d2af"),  # fe06ec2..65c45a0
    "ef60426380ecaf19acb5828d347d21376731345ebfb6fe6391f6f6bcd173e64b": ("paper", "70a40ff74ca56c344986d6433ba2383d9e28c0a89fb1c5e8487d64386854d2af"),  # dde941c..ceaf953
    "1d0af54a43278003764865f3e8368f21cd9840fbaf9f46dc4ef39de64779b646": ("paper_budget", "70a40ff74ca56c344986d6433ba2383d9e28c0a89fb1c5e8487d64386854d2af"),  # 35b9279..35b9279
    "1d66c7c1b0ec6570c1d453f47847e89979626021400309fae4b02b03f4e926fe": ("paper_budget", "70a40ff74ca56c344986d6433ba2383d9e28c0a89fb1c5e8487d64386854d2af"),  # 24ac37b..70f2f14
    "f3d53880554fc31e3353ed6db045294410bcb26adb491b6b2aca9f49f80355f3": ("paper_budget", "70a40ff74ca56c344986d6433ba2383d9e28c0a89fb1c5e8487d64386854d2af"),  # fe06ec2..65c45a0
    "5776cc923b2bbdf942adbbeafc61c600d37e4125e624e524b798122899e0e207": ("paper_budget", "70a40ff74ca56c344986d6433ba2383d9e28c0a89fb1c5e8487d64386854d2af"),  # dde941c..ceaf953
    "a5078fd54e69e3cea1ca188fdf76f7f2b09905ec1af58d22b27c227760eafd2e": ("robustness_boltzmann", "34bd78d06c8f5589ff40bb7b76288f7bc1e208746a51140b567bdac0cf8debb1"),  # 35b9279..70f2f14
    "0699fc9c8071f73259e1164e054039b0436424e154cb2a883a2d6c5a86117b2f": ("robustness_boltzmann", "34bd78d06c8f5589ff40bb7b76288f7bc1e208746a51140b567bdac0cf8debb1"),  # fe06ec2..65c45a0
    "a280a3098d3c3a3b6aad19f67318a46d902b44cbbbe26b1507fd9f6780ffb2df": ("robustness_boltzmann", "34bd78d06c8f5589ff40bb7b76288f7bc1e208746a51140b567bdac0cf8debb1"),  # dde941c..ceaf953
    "a01decc00e6353a6bac89d01b410a4514229fd660507381a59e2573affa771fb": ("scale_m120k", "e6b2484be1bf7140262e1a985b09059cd9d031a617cdb7fd51c9a5f781279ca8"),  # 7e0e5fc..65c45a0
    "c29e6e28d14da5a1429b643cd8bf5f833be202396637c27f08c3b09a06a41775": ("scale_m120k", "e6b2484be1bf7140262e1a985b09059cd9d031a617cdb7fd51c9a5f781279ca8"),  # dde941c..ceaf953
    "c567dc814687625f149f70811992ef708cb50a10958944d5b1dc6175bda7397b": ("scale_m60k", "1e925902e620038c42b62a6530c3fc8801f73abdc7b3a8a1dab72ad283a341ad"),  # 7e0e5fc..65c45a0
    "a223cc1fbfd28c352002c0329d48c0c1e9f5a0a0f13b45e43855066e0effd2dc": ("scale_m60k", "1e925902e620038c42b62a6530c3fc8801f73abdc7b3a8a1dab72ad283a341ad"),  # dde941c..ceaf953
    "fcd5f9d14694b2a586a4ec5803a8823fac8989f385bd6d17965fea0957dec0b2": ("scaling_headline_m120k_default_p60", "e6b2484be1bf7140262e1a985b09059cd9d031a617cdb7fd51c9a5f781279ca8"),  # bfef696..ceaf953
    "704b710af4e239a8fade715af12ac25ebafcc23f505d3d578c344bc5d5dcad3a": ("scaling_headline_m120k_paper_p200_lr0.001", "e6b2484be1bf7140262e1a985b09059cd9d031a617cdb7fd51c9a5f781279ca8"),  # 50cc8b5..ceaf953
    "ae6a19e9f185faec1aecb26c774d1b107732cd47c5ee8c78e6ced142a8168d07": ("scaling_headline_m30k_default_p200_lr0.001", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # a4439bc..ceaf953
    "0ca312663e8e0d9254b3f870368c422ab1781b675aee259c74374541880fbe76": ("scaling_headline_m30k_default_p60", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # 2570c81..65c45a0
    "c3b2ea82d0ad2fcf1902c3d3489d452808e4a2de14587fe77bb59d6b6c8dd0de": ("scaling_headline_m30k_default_p60", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # dde941c..ceaf953
    "9c818cb2ff819ac188bcb1c1c3ae53c9308c4ac684271f1eef27823f2602e47a": ("scaling_headline_m30k_paper_p200", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # 2570c81..65c45a0
    "bc71cbe17d1bbc72f27684e6f5651da4dec5eaeaaf0ae89adad9df0162bb8c26": ("scaling_headline_m30k_paper_p200", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # dde941c..ceaf953
    "abb3d00f8d6037f18f47091f4a79eb1752b3f4d8df8b28b2d60796b040d141b8": ("scaling_headline_m30k_paper_p200_lr0.001", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # 43bf75c..ceaf953
    "3db7df60ddb67376b020841bdda6febdcdd8ad983c18ee03da44f42d40acf353": ("scaling_headline_m480k_default_p60", "b1b0d2d561c77834fa34405fbeb4805b81a861643b357424956cfcd1574c92cb"),  # bfef696..ceaf953
    "611626535bf94b9f7d867d3aa1eca1ffb3d01a82b127179431d1b43dfc6cebd5": ("scaling_headline_m480k_paper_p200_lr0.001", "b1b0d2d561c77834fa34405fbeb4805b81a861643b357424956cfcd1574c92cb"),  # a4439bc..ceaf953
    "142bf079fe46f8da1bf8c22c384fd7fefbe0dfd953d032ce65c4df3e917fa830": ("scaling_m120k_default_p60", "5329e42f4ecc8b2dac2e527a8b9baeaba429fde40b6a5943dab7dffe6655fa2f"),  # 2570c81..65c45a0
    "c5ad2993bf31916a9720b12765769a0d63e6132ea37d1e05e92660bc5352f8dd": ("scaling_m120k_default_p60", "5329e42f4ecc8b2dac2e527a8b9baeaba429fde40b6a5943dab7dffe6655fa2f"),  # dde941c..ceaf953
    "b049dc4e463969754d485cf99ed0d006aecc9751ba8b555404e09f1bcca74202": ("scaling_m120k_paper_p200", "5329e42f4ecc8b2dac2e527a8b9baeaba429fde40b6a5943dab7dffe6655fa2f"),  # 2570c81..65c45a0
    "a5b23f788b4a1ad6f3edc7156c117e2b727a466ff25ffb9979dba92b01c76714": ("scaling_m120k_paper_p200", "5329e42f4ecc8b2dac2e527a8b9baeaba429fde40b6a5943dab7dffe6655fa2f"),  # dde941c..92b16b2
    "0fd13bf3515a69e1b359b9c74deafcf83acc9f1434366170082f0eb6cbf49566": ("scaling_m120k_paper_p200_lr0.001", "5329e42f4ecc8b2dac2e527a8b9baeaba429fde40b6a5943dab7dffe6655fa2f"),  # 178eb19..ceaf953
    "ffce67e7928ac1d2eac845ba7a5f54eaeee48c951e2249707bd50909c3a088ef": ("scaling_m240k_default_p60", "7e8419205733116cef921b2fa05d66f83ae10294263b6029af561deaa0f25c27"),  # 2570c81..65c45a0
    "8181620189e82b8aa002a986ba4e2606c110092e9fc190180c7e88fbba2e8a53": ("scaling_m240k_default_p60", "7e8419205733116cef921b2fa05d66f83ae10294263b6029af561deaa0f25c27"),  # dde941c..ceaf953
    "2cf87a223d58be5c55549cc34cff6ebbf86f318e97042a38655a5f06064ca7e5": ("scaling_m2628k_default_p60", "b94c0ab6575da468a3639a8843a3f7d6f4cdcf91056c600981c67ed9b0891020"),  # 2bcabe5..ec462bd
    "52c28ad928342b56fbfbf7f4440d6ed48104c52377afcb27625f506388650703": ("scaling_m30k_default_p200", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # 2570c81..65c45a0
    "cf5b22429853c6cb590c2eb5b3aabab4399c0e1ccfbf22cb5d9344eb20480296": ("scaling_m30k_default_p200", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # dde941c..ceaf953
    "1034b18e97f2a13fd896584a9ee7580dee8ced743fb05f9e1a84f081ad613ec4": ("scaling_m30k_default_p200_lr0.001", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # 43bf75c..ceaf953
    "6379262b3e8fdae0026a18fec7d34e668e8105a59237f1924d735a4e6f4a92ba": ("scaling_m30k_default_p60", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # 2570c81..65c45a0
    "ae54069c49a9568d7544d279a92a402bf8739d2c2468be8f0beda249b795e3bd": ("scaling_m30k_default_p60", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # dde941c..ceaf953
    "d661b45f47b422584ff3e24ebb76f41414e9703bb94383cb8fcb93234560391d": ("scaling_m30k_paper_p200", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # 2570c81..65c45a0
    "0df40d63ebe95913eb6d600ac1ae11afcba8c7a8eeb9ed7975eb4b6a97ac967f": ("scaling_m30k_paper_p200", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # dde941c..ceaf953
    "e4fa573da3d83878c58f7762e14c6a14ee34f7d26025345e769ea5d63ef01052": ("scaling_m30k_paper_p200_lr0.001", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # 285514b..ceaf953
    "aeb231de904ec6f95c1d86699f4c40019e6fbd92c9cf57d07b6687ee4a377493": ("scaling_m30k_paper_p60", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # 2570c81..65c45a0
    "a7bf82164553884fdda99e2f0560b7a27e18634436431d5ededb8570c6e6b542": ("scaling_m30k_paper_p60", "610cb18f0d6fa10ae3f26f3c6035b5126626f066f18c2a23e381657ee94bff6a"),  # dde941c..ceaf953
    "9a8387ad0eb3f0b894b40920f1ee6bd05186071d8a79aea9536fdb7c0a7b7e41": ("scaling_m480k_default_p60", "7b5da7f97998f4f24b8ab94bbcb63a949aa5c5341197e4e4f26068eecb498d83"),  # 2570c81..65c45a0
    "b82101913594f32af58428e560e4ec706c1ee6feedd8ccccff765af2bbc321e6": ("scaling_m480k_default_p60", "7b5da7f97998f4f24b8ab94bbcb63a949aa5c5341197e4e4f26068eecb498d83"),  # dde941c..ceaf953
    "a83208c79e21078e46bd9c68971b5871c1e02da499cd8d8e8cbfa3fca7598d89": ("scaling_m480k_paper_p200_lr0.001", "7b5da7f97998f4f24b8ab94bbcb63a949aa5c5341197e4e4f26068eecb498d83"),  # 50cc8b5..ceaf953
    "bae7e5077260cba8527ea9b9fc14e8aa8dd401f3399a126316a9d017436b99db": ("scaling_m60k_default_p60", "34a10afb34e243b8c4b33cee64551f5aba8b859e42c14938663aae852497e765"),  # 2570c81..65c45a0
    "a96703142730d73c4b07891eb369855517117f9be4206c7979b3ca31eafdf9d8": ("scaling_m60k_default_p60", "34a10afb34e243b8c4b33cee64551f5aba8b859e42c14938663aae852497e765"),  # dde941c..ceaf953
    "61adc04ac46488d5661125c748bac95417a658a2fc03f5b8d985ed1bd3a9ca90": ("scaling_m60k_paper_p200", "34a10afb34e243b8c4b33cee64551f5aba8b859e42c14938663aae852497e765"),  # 2570c81..65c45a0
    "a989fd50915e1dabe617d1d75b035639dd980bdc9d50a2bacd13ddf4c8d9042c": ("scaling_m60k_paper_p200", "34a10afb34e243b8c4b33cee64551f5aba8b859e42c14938663aae852497e765"),  # dde941c..92b16b2
    "a6a1fb65fd0836460fdf4255f1e88bea15060edff6fa1150ee882faaa89364da": ("seeds_s1", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # dde941c..ceaf953
    "eabcf128c168d9f6c837da02943e196e1ae3406fdfd03e2180f2ba185758e95a": ("seeds_s2", "eb13ca68d8a28b18f7f78aaa77cd2d3dcd1fa0b57e552d55d46cb6ef9f00bd07"),  # dde941c..ceaf953
    "5e4829a76430c1f473085d9e3a1d6e19bad19fd567ae3e0e54b4333169d05c35": ("smoke", "6c7657d1ed9720098c1b47887609e726c67d8c85cef8ce92b57a76535d291bde"),  # 35b9279..70f2f14
    "fe6d39dac2afdcdf975a5257dab2faeb3db1d86d92e98b67174e283c3a0b9fdc": ("smoke", "6c7657d1ed9720098c1b47887609e726c67d8c85cef8ce92b57a76535d291bde"),  # fe06ec2..65c45a0
    "e0f4cf596c868b13e73fbdde6bcc7ef1e2a7cd82626967ece55984e37c55fb27": ("smoke", "6c7657d1ed9720098c1b47887609e726c67d8c85cef8ce92b57a76535d291bde"),  # dde941c..ceaf953
    "2d6730d85229d8ba6664199f63d965c57d1c414efeacc4d7a58b9465e92db716": ("split_examples", "34a1919aa24b63cfa04d51f12f3a1c77a8b50a56bf72e46b4fb5934e60da4fb7"),  # db86548..65c45a0
    "35b334f396b0221f628fde697f21349ba2817725722f4698db847f1e77014c23": ("split_examples", "34a1919aa24b63cfa04d51f12f3a1c77a8b50a56bf72e46b4fb5934e60da4fb7"),  # dde941c..ceaf953
}


def format1_study(config_sha256: str) -> tuple[str, str] | None:
    """(config name, study hash) of a format 1 session's ``config_sha256`` (:data:`FORMAT1_STUDIES`),
    or None when no format 1 page wrote it."""
    return FORMAT1_STUDIES.get(config_sha256)


@dataclass(frozen=True)
class StudyPairs:
    """What a session of this study may contain.

    Attributes:
        test_pairs: per episode, the set of test pairs (a, b) the page asks from.
        preferences: |P|. queries: the number of queries a scored session answers.
        trajectories: T.
    """

    test_pairs: dict[int, set[tuple[int, int]]]
    preferences: int
    queries: int
    trajectories: int


def study_pairs(config, pool_episode_index: np.ndarray, costs: np.ndarray, preferences: int) -> StudyPairs:
    from ..evaluation.active import test_query_pool

    candidates = test_query_pool(pool_episode_index, costs, config)
    test_pairs: dict[int, set[tuple[int, int]]] = {int(e): set() for e in np.unique(pool_episode_index)}
    for (a, b), e in zip(candidates.pairs.tolist(), candidates.episode.tolist()):
        test_pairs[int(e)].add((a, b))
    return StudyPairs(test_pairs, preferences, config.dataset.queries, costs.shape[0])


def session_problem(session: Session, path: Path, config, allowed: StudyPairs) -> str | None:
    """Why a well-formed session cannot belong to this study, in one line naming the file and
    the key; None when it can."""
    mine = study_sha256(config)
    legacy = format1_study(session.config_sha256)
    if legacy is not None and legacy[1] != mine:
        return (f"{path}: key 'config_sha256': a format 1 session of configs/{legacy[0]}.yaml as it then was, whose "
                f"study ({', '.join(STUDY_SECTIONS)}) differs from this config's")
    if session.config_sha256 != mine and legacy is None:
        return (f"{path}: key 'config_sha256': the session belongs to another study ({session.config}, "
                f"hash {session.config_sha256[:12]}…), not to this config")
    if session.episode not in allowed.test_pairs:
        return f"{path}: key 'episode': {session.episode} is not an episode of this study ({', '.join(map(str, sorted(allowed.test_pairs)))})"
    if session.queries_total != allowed.queries:
        return (f"{path}: key 'queries_total': {session.queries_total}, but this study scores sessions of "
                f"dataset.queries = {allowed.queries} queries")
    for k, answer in enumerate(session.answers):
        if tuple(answer["pair"]) not in allowed.test_pairs[session.episode]:
            return (f"{path}: key 'answers[{k}].pair': {answer['pair']} is not a test pair of episode {session.episode}; "
                    "the page asks test pairs only")
    for key in ("stated_preference", "revealed_preference"):
        value = getattr(session, key)
        if value is not None and value >= allowed.preferences:
            return f"{path}: key '{key}': {value} is not a preference id (0 to {allowed.preferences - 1})"
    return None


@dataclass(frozen=True)
class SessionSet:
    """A folder of sessions, as one stage read it.

    Attributes:
        scored, incomplete, experimenter: the sessions of each kind (see the module's docstring).
        refused: one line per refused file, naming the file and the key.
        snapshot: the identity of exactly the files read
            (:func:`prefstudy.core.artifacts.folder_snapshot_hash`).
    """

    scored: tuple[Session, ...]
    incomplete: tuple[Session, ...]
    experimenter: tuple[Session, ...]
    refused: tuple[str, ...]
    snapshot: str

    @property
    def counts(self) -> dict[str, int]:
        return {"scored": len(self.scored), "incomplete": len(self.incomplete), "experimenter": len(self.experimenter),
                "refused": len(self.refused)}


def load_sessions(folder: Path, problem=lambda session, path: None, include_experimenter: bool = False) -> SessionSet:
    """Every ``*.json`` of ``folder``, each read once and sorted into scored, incomplete,
    experimenter or refused (``problem(session, path) -> line or None`` adds the study's checks)."""
    paths = sorted(Path(folder).glob("*.json")) if Path(folder).is_dir() else []
    kinds: dict[str, list] = {"scored": [], "incomplete": [], "experimenter": [], "refused": []}
    hashes = {}
    for path in paths:
        try:
            content = path.read_bytes()
        except OSError as error:
            kinds["refused"].append(f"{path}: not readable ({error.strerror or error})")
            continue
        hashes[path.name] = hashlib.sha256(content).hexdigest()
        try:
            session = session_from_bytes(path, content)
        except ArtifactError as error:
            kinds["refused"].append(str(error))
            continue
        why = problem(session, path)
        if why is not None:
            kinds["refused"].append(why)
        elif session.mode == "experimenter" and not include_experimenter:
            kinds["experimenter"].append(session)
        elif session.complete and session.stated_preference is not None:
            kinds["scored"].append(session)
        else:
            kinds["incomplete"].append(session)
    return SessionSet(*(tuple(kinds[k]) for k in ("scored", "incomplete", "experimenter", "refused")),
                      folder_snapshot_hash(hashes))


def session_guess(session: Session, costs: np.ndarray, choice) -> int:
    """The exact posterior's MAP for a session's answers at its assumed beta, by the page's rule
    (:func:`prefstudy.data.posterior.session_map`)."""
    pairs = np.array([a["pair"] for a in session.answers], dtype=np.int64).reshape(-1, 2)
    codes = np.array([ANSWER_CODES[a["answer"]] for a in session.answers], dtype=np.int64)
    likelihood = choice.probabilities(costs[pairs[:, 0]], costs[pairs[:, 1]], session.assumed_beta)  # (L, |P|, 3)
    return session_map(sequence_log_posterior(likelihood, codes), session.session_id)


def _study_checks(config, stage_folders: tuple[Path, Path]):
    """(costs, choice model, problem function) for the study's sessions."""
    from ..core.artifacts import load_npz
    from ..data.dataset import load_choice_model
    from ..planning.pool import load_pool
    from ..planning.preferences import preference_space

    pool_folder, users_folder = stage_folders
    costs = np.asarray(load_npz(Path(users_folder) / "costs.npz")["costs"])
    choice = load_choice_model(users_folder)
    pool = load_pool(Path(pool_folder) / "trajectory_pool.json")
    allowed = study_pairs(config, pool.episode_index, costs, preference_space(config).size)

    def problem(session: Session, path: Path) -> str | None:
        why = session_problem(session, path, config, allowed)
        if why is None and session.revealed_preference is not None:
            guess = session_guess(session, costs, choice)
            if guess != session.revealed_preference:
                why = (f"{path}: key 'revealed_preference': {session.revealed_preference}, but its answers give {guess} "
                       "under this study's costs and choice model")
        return why

    return costs, choice, problem


def stage_folders(config) -> tuple[Path, Path]:
    from ..core.artifacts import stage_dir

    return stage_dir(config.name, "02_trajectory_pool"), stage_dir(config.name, "03_simulated_users")


@dataclass(frozen=True)
class SessionScores:
    """Stage 06's reading of the sessions: ``found`` (what was read), ``rows`` (TPR and AOR as
    notebook 04's evaluation rows, None when no session is scored)."""

    found: SessionSet
    rows: pd.DataFrame | None


def evaluate_sessions(config, folder: Path, draws: int = 1000, include_experimenter: bool = False) -> SessionScores:
    """TPR and AOR of the page's guess (the exact posterior's MAP at each session's assumed beta,
    :func:`session_guess`) against each scored session's stated preference; each session is
    scored alone. Refused sessions are printed, one line each."""
    from ..data.dataset import DatasetSplit
    from ..data.targets import answer_codes
    from ..measures.scoring import TestContext, evaluate
    from ..planning.preferences import preference_space

    space = preference_space(config)
    costs, choice, problem = _study_checks(config, stage_folders(config))
    found = load_sessions(folder, problem, include_experimenter)
    for line in found.refused:
        print(f"refused: {line}")
    if not found.scored:
        return SessionScores(found, None)
    queries = np.array([[a["pair"] for a in s.answers] for s in found.scored], dtype=np.int64)
    choices = np.array([[ANSWER_CODES[a["answer"]] for a in s.answers] for s in found.scored], dtype=np.int8)
    stated = np.array([s.stated_preference for s in found.scored], dtype=np.int64)
    predicted = np.array([session_guess(s, costs, choice) for s in found.scored], dtype=np.int64)
    split = DatasetSplit("sessions", {"preferences": np.unique(stated), "queries": queries,
                                      "example_sequence": np.arange(len(stated)), "example_preference": stated,
                                      "choices_none": choices})
    context = TestContext(split, costs, answer_codes(queries, costs, choice.tau), np.zeros(space.size, bool), space,
                          config, choice, np.zeros(0, np.int64))
    return SessionScores(found, pd.DataFrame(evaluate(context, predicted, None, "exact posterior (people)", config.seed, draws)))


def skipped_rows(found: SessionSet, folder: Path, include_incomplete: bool) -> list[dict]:
    """One row per session of ``found`` the export leaves out (:data:`~prefstudy.session.export.SKIPPED_COLUMNS`):
    the file, the session, the reason (refused, incomplete, experimenter) and what to do about it."""
    rows = []
    files = sorted(Path(folder).glob("*.json")) if Path(folder).is_dir() else []
    for line in found.refused:
        path = next((p for p in files if line.startswith(f"{p}: ")), None)
        rows.append({"file": str(path or ""), "session": path.stem if path else "", "reason": "refused",
                     "detail": line[len(f"{path}: "):] if path else line})
    for session in () if include_incomplete else found.incomplete:
        told = (f"{len(session.answers)} of {session.queries_total} answers" if not session.complete
                else "every answer, but no stated preference")
        rows.append({"file": str(Path(folder) / f"{session.session_id}.json"), "session": session.session_id,
                     "reason": "incomplete", "detail": f"{told}; --include-incomplete exports it"})
    for session in found.experimenter:
        rows.append({"file": str(Path(folder) / f"{session.session_id}.json"), "session": session.session_id,
                     "reason": "experimenter", "detail": "opened with ?experimenter=1; --include-experimenter exports it"})
    return sorted(rows, key=lambda row: row["file"])


def export_sessions(config, out: Path | None = None, include_incomplete: bool = False,
                    include_experimenter: bool = False) -> tuple[Path, dict[str, int]]:
    """The study's sessions, one row per answer (:data:`~prefstudy.session.export.COLUMNS`), to a
    CSV (default ``data/<config>/sessions.csv``), written atomically: the scored ones, and the
    incomplete ones too when asked (the ``complete`` column tells them apart). Each session
    left out is named with its reason, one line each on stderr and one row each in the
    companion ``<out stem>.skipped.csv`` beside it (written even when empty, so an old one never
    stays); so is each browser time that cannot be read (its ``decision_s`` left empty).

    Returns:
        (the file written, how many sessions were exported and how many skipped, by reason).
    """
    from ..core.artifacts import data_root
    from .export import SKIPPED_COLUMNS, export_table, say_skipped, skipped_path, write_csv

    folder = data_root() / config.name / "sessions"
    _, _, problem = _study_checks(config, stage_folders(config))
    found = load_sessions(folder, problem, include_experimenter)
    sessions = [*found.scored, *(found.incomplete if include_incomplete else ())]
    table, notes = export_table([(s, folder / f"{s.session_id}.json") for s in sessions])
    skipped = skipped_rows(found, folder, include_incomplete)
    out = Path(out) if out is not None else data_root() / config.name / "sessions.csv"
    write_csv(out, table, "export")
    write_csv(skipped_path(out), pd.DataFrame(skipped, columns=SKIPPED_COLUMNS), "list of skipped sessions")
    say_skipped(skipped)
    for line in notes:
        print(f"note: {line}", file=sys.stderr)
    counts = {"exported": len(sessions), "skipped incomplete": 0 if include_incomplete else len(found.incomplete),
              "skipped experimenter": len(found.experimenter), "skipped refused": len(found.refused)}
    return out, counts
