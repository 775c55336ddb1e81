"""Constants of the RoboTHOR 2021 ObjectNav task (spec section 1)."""

TARGET_TYPES: tuple[str, ...] = (
    "AlarmClock",
    "Apple",
    "BaseballBat",
    "BasketBall",
    "Bowl",
    "GarbageCan",
    "HousePlant",
    "Laptop",
    "Mug",
    "SprayBottle",
    "Television",
    "Vase",
)
TARGET_INDEX: dict[str, int] = {name: i for i, name in enumerate(TARGET_TYPES)}

DIFFICULTIES: tuple[str, ...] = ("easy", "medium", "hard")
SPLITS_WITHOUT_PATHS: frozenset[str] = frozenset({"test"})

MAX_STEPS = 500
GRID_SIZE = 0.25
