"""Build the ``household3d`` suite from Debian's Sweet Home 3D furniture catalogs (how it was made).

The suite file ``viewvote/data/suites/household3d/suite.toml`` and its ``ATTRIBUTION.md`` are written
by this script from the hand-written table :data:`MEMBERS` below and the catalogs' own fields::

    apt-get install sweethome3d-furniture
    python tools/household3d_suite.py check            # duplicate groups, near copies, kept-out matches
    python tools/household3d_suite.py sheets OUT/      # contact sheets of every candidate (no network)
    python tools/household3d_suite.py write            # suite.toml + ATTRIBUTION.md

**How the table was written.** Every candidate's two labels come from what the object is: its name,
catalog category and tags, its textures and two rendered views per model (``sheets``), looked at
before any network saw any of them; they are never changed after an answer.

* ``labels``: the ImageNet-1k classes (or a WordNet word or WNID whose hyponyms are classes: the
  WordNet word ``chair`` accepts the folding, rocking and barber chairs) that name what the object
  is; empty where ImageNet has no class for it (a stool, a baseball cap): such a member counts only
  in recognition by example.
* ``category``: one word of :data:`CATEGORIES`, each a WordNet noun synset; no category lies below
  another in WordNet, so a category answer is right or wrong, never right but general.

**Which candidates became members.** Doors, windows, people, trees, road marks, wall switches, bank
notes and other things no robot picks were never candidates. A candidate was dropped when it fits
no category of at least 4 members (televisions: 3, toilets: 3, cameras: 2), when what it is is
ambiguous (a cabinet with a sink, a chest of drawers named "Chest"), or when it is a near copy of
another by eye though not by signature (the 12 oz and highball glasses, the two versions of a
concept sedan, the 2- and 4-zone induction hobs). Each category then keeps at most
:data:`PER_CATEGORY` members, taken in turn from the catalogs in :data:`CATALOGS` order and in each
catalog's own order: a rule fixed before anything was classified.

**Kept out** for independent checks of the project, by name and by content: the Blend Swap CC-0
catalog's Mailbox (``mofx_mailbox``), both Umbrella models, Barrel and Basketball, and everything
the realscan suite keeps out (milk, ketchup, barbecue sauce, moka pots, the white-and-yellow mug,
panda, teapot, soccer balls; so the Scopia teapot, the CC-0 milk carton, the CC-BY soccer ball and
espresso kettle (a moka pot) are never candidates). ``check`` computes the kept-out models' file
hashes and mesh signatures from the installed package and fails if a member matches one.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from viewvote.model.archive import materialize
from viewvote.model.geometry import NEAR, mesh_signature
from viewvote.model.model3d import model_sha256
from viewvote.model.sh3f import Catalog, CatalogItem, find_catalog, read_catalog

SUITE_DIR = Path(__file__).resolve().parent.parent / "viewvote" / "data" / "suites" / "household3d"
PACKAGE = "sweethome3d-furniture"
PACKAGE_VERSION = "1.8"
CATALOGS = ("BlendSwap-CC-0", "BlendSwap-CC-BY", "KatorLegaz", "Scopia")
PER_CATEGORY = 6
"""Most members per category (taken in turn from the catalogs)."""

KEPT_OUT_MODELS = (
    ("BlendSwap-CC-0", "blendswap-cc-0/mofx_mailbox/mofx_mailbox.obj"),
    ("BlendSwap-CC-0", "blendswap-cc-0/umbrella/umbrella.obj"),
    ("BlendSwap-CC-0", "blendswap-cc-0/umbrellaFolded/umbrellaFolded.obj"),
    ("BlendSwap-CC-0", "blendswap-cc-0/barrel/barrel.obj"),
    ("BlendSwap-CC-0", "blendswap-cc-0/basketball/basketball.obj"),
)
"""The models kept for independent checks of the project (never loaded but to hash them)."""

KEPT_OUT_WORDS = re.compile(
    r"mailbox|umbrella|barrel|basketball|milk|ketchup|bbq|barbecue|moka|white_yellow_mug|panda|teapot|soccer",
    re.IGNORECASE,
)
"""No member's name, file, catalog name, tags or description may match."""

CATEGORIES: dict[str, str] = {
    "chair": "chair.n.01",
    "sofa": "sofa.n.01",
    "table": "table.n.02",
    "bed": "bed.n.01",
    "lamp": "lamp.n.02",
    "bookcase": "bookcase.n.01",
    "wardrobe": "wardrobe.n.01",
    "cabinet": "cabinet.n.01",
    "stool": "stool.n.01",
    "bench": "bench.n.01",
    "bottle": "bottle.n.01",
    "cup": "cup.n.01",
    "glass": "glass.n.02",
    "vase": "vase.n.01",
    "bowl": "bowl.n.03",
    "houseplant": "houseplant.n.01",
    "washbasin": "washbasin.n.01",
    "bathtub": "bathtub.n.01",
    "refrigerator": "refrigerator.n.01",
    "stove": "stove.n.01",
    "coffee maker": "coffee_maker.n.01",
    "computer": "computer.n.01",
    "telephone": "telephone.n.01",
    "loudspeaker": "loudspeaker.n.01",
    "car": "car.n.01",
    "truck": "truck.n.01",
    "radiator": "radiator.n.02",
    "footwear": "footwear.n.02",
    "clothing": "clothing.n.01",
    "box": "box.n.01",
    "ashcan": "ashcan.n.01",
    "animal": "animal.n.01",
    "measuring instrument": "measuring_instrument.n.01",
    "tool": "tool.n.01",
    "musical instrument": "musical_instrument.n.01",
    "food": "food.n.01",
    "toy": "plaything.n.01",
}
"""The suite's categories: word -> WordNet 3.0 noun synset."""

# WNIDs that pick one sense where a word has several.
CAR = "n02958343"  # car.n.01 (not the railway cars of car.n.02)
DRINKING_GLASS = "n03438257"  # glass.n.02
BREAD = "n07679356"  # bread.n.01 (not meat loaf, a loaf of another sense)
FOOTWEAR = "n03381126"  # footwear.n.02: shoes, boots, slippers (not socks and tights)
SHADED = ["table lamp", "lampshade"]
BOWL = ["mixing bowl", "soup bowl"]
BATH = ["bathtub", "tub"]


@dataclass(frozen=True)
class Member:
    """One hand-labelled candidate: catalog stem, model folder, category, accepted labels, what it is."""

    catalog: str
    folder: str
    category: str
    labels: tuple[str, ...]
    what: str


def _m(catalog: str, folder: str, category: str, labels: list[str], what: str) -> Member:
    return Member(catalog, folder, category, tuple(labels), what)


C0, BY, KL, SC = CATALOGS

MEMBERS: tuple[Member, ...] = (
    # ---- chairs ----
    _m(C0, "armchair", "chair", ["chair"], "a green plastic stacking armchair on chrome tube legs"),
    _m(C0, "oakChair", "chair", ["chair"], "a dark oak Windsor-style spindle-back dining chair"),
    _m(C0, "plasticChair", "chair", ["chair"], "a blue plastic shell chair on four thin black legs"),
    _m(C0, "relaxChair", "chair", ["chair"], "a chrome and white leather chaise longue on a black base"),
    _m(C0, "deckChair", "chair", ["chair"], "a wooden folding deck chair with blue and white striped canvas"),
    _m(C0, "sillaBlanca", "chair", ["chair"], "a white tulip chair on a pedestal foot with a green seat cushion"),
    _m(BY, "cafe_set_mota_chair", "chair", ["chair"], "a grey tub chair on four thin legs (cafe set)"),
    _m(BY, "cafe_set_tonon_chair", "chair", ["chair"], "a grey upholstered dining chair with a ribbed back"),
    _m(BY, "chair_deck", "chair", ["chair"], "a wooden slatted sun lounger on curved metal runners"),
    _m(BY, "childChair", "chair", ["chair"], "a small blue plastic child's chair"),
    _m(KL, "cafe-chair", "chair", ["chair"], "a green slatted metal folding cafe chair"),
    _m(KL, "mid-century-chair", "chair", ["chair"], "a white tufted leather mid-century armchair on tapered legs"),
    _m(SC, "ext_chair", "chair", ["chair"], "a white outdoor lounge armchair with cushions"),
    _m(SC, "silla_teca", "chair", ["chair"], "a teak garden armchair with a slatted back"),
    # ---- sofas ----
    _m(C0, "L_shaped_sofa", "sofa", ["studio couch"], "a grey L-shaped corner sofa"),
    _m(C0, "sofa", "sofa", ["studio couch"], "a black leather corner sofa"),
    _m(C0, "couch", "sofa", ["studio couch"], "a beige fabric sofa on a chrome frame with cushions"),
    _m(BY, "cornerSofa", "sofa", ["studio couch"], "a beige fabric corner sofa with scatter cushions"),
    _m(BY, "sofa2", "sofa", ["studio couch"], "a grey sofa on a tubular chrome frame"),
    _m(KL, "futon-couch", "sofa", ["studio couch"], "a red futon couch on a black metal frame"),
    _m(KL, "mid-century-bench-sofa", "sofa", ["studio couch"], "an orange tufted mid-century bench sofa on tapered legs"),
    _m(SC, "clear_sofa", "sofa", ["studio couch"], "a light beige three-seat sofa with cushions"),
    _m(SC, "simple_sofa", "sofa", ["studio couch"], "a two-seat sofa, grey frame with red seat cushions"),
    # ---- tables ----
    _m(C0, "oakTable", "table", ["dining table"], "a round dark oak dining table on a turned pedestal"),
    _m(C0, "poolTable", "table", ["pool table"], "a pool table with green cloth and balls on it"),
    _m(C0, "tableWithTablecloth", "table", ["dining table"], "a round table covered by a red and white checked tablecloth"),
    _m(C0, "technicalTable1", "table", ["desk"], "a grey office desk on adjustable metal legs"),
    _m(BY, "biurko3", "table", ["desk"], "a light wooden writing desk with drawers and a blue cupboard"),
    _m(BY, "cafe_set_mota_table", "table", ["table"], "a small round grey cafe table on a pedestal foot"),
    _m(BY, "cafe_set_tonon_table", "table", ["table"], "a small square dark cafe table on a cross-foot pedestal"),
    _m(KL, "cafe-table", "table", ["table"], "a round grey bistro table on thin curved metal legs"),
    _m(KL, "folding-table", "table", ["table"], "a beige rectangular folding table on black metal legs"),
    _m(KL, "glass-dining-table", "table", ["dining table"], "a glass-topped dining table on black legs"),
    _m(SC, "ext_table", "table", ["table"], "a low square wooden garden table"),
    _m(SC, "black_table", "table", ["dining table"], "a black rectangular dining table"),
    # ---- beds ----
    _m(C0, "bed1", "bed", ["bed"], "a single bed with a white metal frame and green bedding"),
    _m(C0, "bed2", "bed", ["bed"], "a double bed with a dark wooden slatted frame and blue bedding"),
    _m(C0, "bedWithTexture", "bed", ["bed"], "a low wooden double bed with a black and white checked cover"),
    _m(BY, "bunkBed", "bed", ["bed"], "a white metal bunk bed with blue mattresses"),
    _m(BY, "juniorBed", "bed", ["bed"], "a child's bed with light wooden ends and lilac bedding"),
    _m(SC, "bed1", "bed", ["bed"], "a wooden double bed with a red and yellow striped cover"),
    _m(SC, "iron_bed", "bed", ["bed"], "a black wrought-iron single bed with grey bedding"),
    _m(SC, "day_bed_frame", "bed", ["bed", "studio couch"], "a grey metal day bed frame with a mattress"),
    # ---- lamps ----
    _m(C0, "desklamp", "lamp", SHADED, "a table lamp with a white dome shade on a brass stem and base"),
    _m(BY, "lamp", "lamp", SHADED, "a table lamp with a white conical shade on a stack of pebbles"),
    _m(KL, "pedestal-vase-lamp", "lamp", SHADED, "a table lamp with a white shade on a blue vase-shaped pedestal"),
    _m(SC, "desk_lamp1", "lamp", ["table lamp"], "a black desk lamp with a curved arm and a round weighted base"),
    _m(SC, "desk_lamp2", "lamp", ["table lamp"], "a desk lamp with a red head on a thin arched stem"),
    _m(SC, "little_lamp1", "lamp", SHADED, "a table lamp with a beige shade on a turned wooden base"),
    # ---- bookcases ----
    _m(C0, "bookcase", "bookcase", ["bookcase"], "a light wooden bookcase with two glass doors"),
    _m(C0, "verticalShelves", "bookcase", ["bookcase"], "a tall narrow white shelf tower with dark red boxes"),
    _m(BY, "bookcase", "bookcase", ["bookcase"], "a white bookcase with open shelves over cupboards"),
    _m(KL, "full-bookcase", "bookcase", ["bookcase"], "a tall white bookcase filled with books"),
    _m(SC, "kids_shelves", "bookcase", ["bookcase"], "a tall white open shelving bookcase"),
    # ---- wardrobes ----
    _m(C0, "wardrobeWithSlidingDoors", "wardrobe", ["wardrobe"], "a black wardrobe with white-panelled sliding doors"),
    _m(BY, "wardrobe", "wardrobe", ["wardrobe"], "a light wooden two-door wardrobe with drawers below"),
    _m(BY, "wardrobe2", "wardrobe", ["wardrobe"], "a grey and white wardrobe with mirrored sliding doors"),
    _m(SC, "wardrobe1", "wardrobe", ["wardrobe"], "a tall dark red wooden wardrobe with four doors"),
    # ---- cabinets ----
    _m(C0, "glassDoorCabinet", "cabinet", ["china cabinet", "cabinet"], "a light wood kitchen wall cabinet with a glass door"),
    _m(C0, "highCabinet", "cabinet", ["cabinet"], "a tall light wood kitchen cabinet with a built-in oven"),
    _m(C0, "lowerCabinet", "cabinet", ["cabinet"], "a light wood kitchen base cabinet with a grey worktop, drawer and door"),
    _m(
        BY, "kitchenDrawersCabinet", "cabinet", ["cabinet"], "a white kitchen base cabinet of three drawers with a wooden worktop"
    ),
    _m(BY, "kitchenIsland", "cabinet", ["cabinet"], "a white panelled kitchen island cabinet with a wooden worktop"),
    _m(BY, "kitchenLowerCabinet", "cabinet", ["cabinet"], "a white two-door kitchen base cabinet with a wooden worktop"),
    _m(C0, "lowerCornerCabinet", "cabinet", ["cabinet"], "a light wood kitchen corner base cabinet with a grey worktop"),
    _m(BY, "tvStand", "cabinet", ["cabinet"], "a low dark wooden TV cabinet with doors on short metal legs"),
    # ---- stools ----
    _m(C0, "silla2", "stool", [], "a bar stool with a perforated wooden seat on a chrome gas-lift column"),
    _m(C0, "stool", "stool", [], "a black bar stool with a low back on splayed metal legs"),
    _m(C0, "stool2", "stool", [], "a round-topped wooden bar stool on four legs with rungs"),
    _m(BY, "green_stool", "stool", [], "a small green three-legged stool"),
    _m(KL, "bar-stool", "stool", [], "a grey swivel bar stool with a shell seat on a column"),
    _m(SC, "kitchen_stool", "stool", [], "a kitchen stool with a blue and white shell seat on a wire frame"),
    # ---- benches ----
    _m(C0, "bench", "bench", ["park bench"], "a park bench with wooden slats on green bent-tube legs"),
    _m(C0, "pianoBench", "bench", ["bench"], "a black padded piano bench"),
    _m(KL, "concrete-bench", "bench", ["park bench"], "a park bench with wooden slats on grey concrete ends"),
    _m(KL, "painted-bench", "bench", ["park bench"], "a white painted wooden park bench with a back"),
    _m(SC, "littlebank", "bench", ["bench"], "a low backless bench of wooden slats on two grey supports"),
    _m(SC, "wood_bank", "bench", ["park bench"], "a white slatted park bench on black cast-iron legs"),
    _m(KL, "bench", "bench", ["bench"], "a blue upholstered backless bench on black legs"),
    # ---- bottles ----
    _m(C0, "mamadeira", "bottle", ["nipple"], "a baby bottle with a teat and a blue-grey cap ring"),
    _m(C0, "yogurtBottle", "bottle", ["bottle"], "a white plastic drinking-yogurt bottle with a blue cap"),
    _m(C0, "flacon", "bottle", ["perfume"], "a tall black perfume bottle with a grey stopper"),
    _m(BY, "beer_bottle", "bottle", ["beer bottle"], "a brown glass beer bottle with a label"),
    _m(KL, "spray-bottle", "bottle", ["bottle"], "a green plastic spray bottle with a trigger nozzle"),
    _m(KL, "red-wine-bottle-01", "bottle", ["wine bottle"], "a dark green red-wine bottle with a label"),
    _m(SC, "wine_bottle", "bottle", ["wine bottle"], "a black wine bottle with a white label"),
    _m(SC, "com_bath", "bottle", ["bottle"], "a grey plastic bathroom bottle with a screw cap"),
    _m(SC, "medicoscopia_bottle", "bottle", ["bottle"], "a yellow medicine bottle with a dropper cap"),
    # ---- cups ----
    _m(C0, "caffe_final", "cup", ["cup", "espresso"], "a white cup of black coffee on a saucer"),
    _m(C0, "plasticCup", "cup", ["cup"], "a blue disposable plastic party cup"),
    _m(BY, "coffee_cup", "cup", ["cup"], "a paper takeaway coffee cup with a sleeve and a lid"),
    _m(SC, "cup", "cup", ["cup"], "a floral porcelain teacup on a saucer"),
    # ---- glasses ----
    _m(C0, "beerGlass", "glass", ["beer glass"], "a grey glass beer mug with a handle"),
    _m(BY, "glass", "glass", ["goblet"], "a grey stemmed wine glass"),
    _m(BY, "cocktailGlass", "glass", ["goblet"], "a grey cocktail (martini) glass"),
    _m(KL, "highball-glass", "glass", [DRINKING_GLASS], "a tall plain blue-grey highball glass"),
    # ---- vases ----
    _m(BY, "tulip", "vase", ["vase"], "red tulips in a round white vase"),
    _m(BY, "white_lily", "vase", ["vase"], "white lilies in a tall blue vase"),
    _m(SC, "vase1", "vase", ["vase"], "a tapered woven-looking light yellow vase"),
    _m(SC, "vase2", "vase", ["vase"], "a ribbed grey ceramic vase"),
    _m(BY, "tulips", "vase", ["vase"], "a bunch of coloured tulips in a grey metal vase"),
    _m(SC, "vase3", "vase", ["vase"], "a dark red bottle-necked vase with a white swirl"),
    # ---- bowls ----
    _m(KL, "bowl", "bowl", BOWL, "a plain grey bowl with one handle"),
    _m(SC, "bowl", "bowl", BOWL, "a plain grey hemispherical bowl"),
    _m(SC, "bowlWithFruits", "bowl", [*BOWL, "orange", "apple"], "a grey bowl holding pears, apples and an orange"),
    _m(SC, "bowlWithSalad", "bowl", BOWL, "a wooden salad bowl filled with salad and tomatoes"),
    # ---- house plants ----
    _m(C0, "littlePlant", "houseplant", ["pot"], "a spiky green plant in a terracotta pot"),
    _m(C0, "augalas", "houseplant", ["pot"], "a trailing pothos plant in a dark pot"),
    _m(BY, "luckyBamboo", "houseplant", ["pot"], "lucky bamboo stalks in a black pot"),
    _m(BY, "mediumIndoorPlant", "houseplant", ["pot"], "a leafy indoor plant in a light blue pot"),
    _m(SC, "maceta", "houseplant", ["pot"], "a broad-leaved plant in a terracotta pot"),
    _m(SC, "ficus", "houseplant", ["pot"], "a small ficus tree in a dark red pot"),
    # ---- washbasins ----
    _m(C0, "washbasin", "washbasin", ["washbasin"], "a white pedestal washbasin with a tap"),
    _m(C0, "modernVanity", "washbasin", ["washbasin"], "a white vanity cabinet with an inset basin"),
    _m(BY, "washbasin_jay_hardy", "washbasin", ["washbasin"], "a white pedestal washbasin with two taps"),
    _m(SC, "bathroom3", "washbasin", ["washbasin"], "a round washbasin set in a green wall-mounted counter"),
    _m(SC, "bathroom4", "washbasin", ["washbasin"], "a square white washbasin with a tap"),
    _m(SC, "bathroom1", "washbasin", ["washbasin"], "a wall-mounted steel washbasin under a mirror panel and light"),
    # ---- bathtubs ----
    _m(BY, "bath_jay_hardy", "bathtub", BATH, "a white rectangular bathtub with taps"),
    _m(SC, "corner_bathtub", "bathtub", BATH, "a white corner bathtub"),
    _m(SC, "jacuzzi", "bathtub", BATH, "a square hot tub with wooden sides full of water"),
    _m(SC, "islandBath", "bathtub", BATH, "a white freestanding oval bathtub with a floor-standing mixer tap"),
    # ---- refrigerators ----
    _m(C0, "refrigerator", "refrigerator", ["refrigerator"], "a black and steel French-door refrigerator with a freezer drawer"),
    _m(C0, "largeFridge", "refrigerator", ["refrigerator"], "a steel side-by-side refrigerator with a water dispenser"),
    _m(KL, "fridge", "refrigerator", ["refrigerator"], "a steel top-freezer refrigerator"),
    _m(SC, "chest-freezer", "refrigerator", ["refrigerator"], "a white chest freezer"),
    # ---- stoves ----
    _m(C0, "mano_cooktop", "stove", ["stove"], "a four-burner gas hob with black cast-iron grates"),
    _m(C0, "stove", "stove", ["stove"], "a steel two-burner gas hob"),
    _m(BY, "largeStove", "stove", ["stove"], "a black range cooker: six gas burners over two ovens"),
    _m(KL, "propane-stove", "stove", ["stove"], "a grey box-shaped propane camping stove with a grate"),
    _m(SC, "induction-cooker-4-zones", "stove", ["stove"], "a black glass four-zone induction hob"),
    # ---- coffee makers ----
    _m(C0, "coffeeBrewer", "coffee maker", ["espresso maker"], "a red and black capsule espresso machine"),
    _m(BY, "coffeePress", "coffee maker", ["coffeepot"], "a steel French press coffee maker with a black handle"),
    _m(KL, "coffee-maker", "coffee maker", ["coffeepot"], "a white drip coffee maker with a glass carafe"),
    _m(SC, "coffee_machine", "coffee maker", ["espresso maker"], "a steel two-group espresso machine"),
    # ---- computers ----
    _m(BY, "laptop", "computer", ["laptop", "notebook"], "a grey open laptop"),
    _m(KL, "apple-ibook-2001", "computer", ["laptop", "notebook"], "a white Apple iBook (2001) laptop, open"),
    _m(KL, "apple-imac-1998", "computer", ["desktop computer"], "a blue translucent Apple iMac (1998)"),
    _m(SC, "apple_pc", "computer", ["desktop computer"], "a white Apple iMac G5 (2004) with its keyboard"),
    _m(SC, "tablet", "computer", [], "a black tablet computer"),
    # ---- telephones ----
    _m(C0, "iphone", "telephone", ["cellular telephone"], "an Apple iPhone 4 smartphone"),
    _m(BY, "mobile", "telephone", ["cellular telephone"], "a black and red mobile phone"),
    _m(BY, "wirelessOfficePhone3", "telephone", ["telephone"], "a black cordless office phone in its base"),
    _m(SC, "phone", "telephone", ["dial telephone"], "a black push-button desk telephone"),
    # ---- loudspeakers ----
    _m(C0, "speaker2", "loudspeaker", ["loudspeaker"], "a black box loudspeaker"),
    _m(C0, "speaker3", "loudspeaker", ["loudspeaker"], "a tall black box loudspeaker"),
    _m(BY, "mp3Station", "loudspeaker", ["loudspeaker"], "a black and red cylindrical portable speaker on a stand"),
    _m(SC, "mp3_base_for_ipad", "loudspeaker", ["loudspeaker"], "a black docking speaker for a tablet"),
    # ---- cars ----
    _m(BY, "fordFocus", "car", [CAR], "a blue Ford Focus hatchback"),
    _m(KL, "concept-sedan-02", "car", [CAR], "a blue rounded concept sedan"),
    _m(SC, "seat_leon", "car", [CAR], "a dark red SEAT Leon hatchback"),
    _m(KL, "VW-new-beetle", "car", [CAR], "a yellow Volkswagen New Beetle"),
    _m(SC, "peugeot-308", "car", [CAR], "a silver Peugeot 308 CC convertible with the roof down"),
    _m(KL, "concept-sedan-01v1", "car", [CAR], "a red concept sedan"),
    _m(SC, "renault-scenic", "car", [CAR], "a beige Renault Scenic compact MPV"),
    _m(SC, "chevrolet", "car", [CAR], "a red Chevrolet Corvette sports car"),
    _m(SC, "suv", "car", [CAR], "a grey Audi-style SUV"),
    _m(SC, "smart-car", "car", [CAR], "a black and silver Smart city car"),
    # ---- trucks ----
    _m(C0, "peterbilt", "truck", ["trailer truck"], "a blue Peterbilt tractor with a long trailer"),
    _m(BY, "dafTruck", "truck", ["trailer truck"], "a white DAF tractor with a curtain-side trailer"),
    _m(SC, "truck", "truck", ["truck"], "a red-cabbed box truck with a grey body"),
    _m(SC, "van", "truck", ["truck"], "a grey panel van"),
    # ---- radiators ----
    _m(C0, "radiator1", "radiator", ["radiator"], "a white flat panel radiator"),
    _m(C0, "radiator2", "radiator", ["radiator"], "a white cast column radiator on wall brackets"),
    _m(C0, "radiator", "radiator", ["radiator"], "a white cast-iron column radiator"),
    _m(BY, "bathroomRadiator", "radiator", ["radiator"], "a white towel-rail radiator with a green towel"),
    _m(BY, "modernRadiator", "radiator", ["radiator"], "a white vertical panel radiator"),
    _m(C0, "radiator3", "radiator", ["radiator"], "a white cast-iron column radiator with feet"),
    _m(BY, "radiatorAndTowels", "radiator", ["radiator"], "a white towel-rail radiator with two brown towels"),
    # ---- footwear ----
    _m(C0, "bootie", "footwear", ["boot"], "a pair of dark blue women's ankle boots"),
    _m(C0, "slippers", "footwear", [FOOTWEAR], "a pair of dark blue terry slippers"),
    _m(SC, "sneakers", "footwear", ["running shoe"], "a pair of red canvas sneakers with white soles"),
    _m(SC, "woman_shoes", "footwear", ["shoe"], "a pair of black high-heeled shoes"),
    _m(SC, "mocassin", "footwear", ["Loafer"], "a pair of black moccasins"),
    # ---- clothing ----
    _m(BY, "suit", "clothing", ["suit"], "a black suit jacket"),
    _m(SC, "robe", "clothing", [], "a dark blue dress laid flat"),
    _m(SC, "casquette", "clothing", [], "a blue and red baseball cap"),
    _m(SC, "chapeau", "clothing", [], "a beige fedora with a black band"),
    _m(SC, "casque", "clothing", ["crash helmet"], "a red, black and white motorcycle helmet"),
    _m(SC, "short-shadows", "clothing", [], "a pair of grey shorts laid flat"),
    _m(SC, "pantalon-shadows", "clothing", [], "a pair of grey trousers laid flat"),
    _m(SC, "blouson", "clothing", [], "a dark blue jacket laid flat"),
    _m(SC, "jupe", "clothing", [], "a pink-brown skirt laid flat"),
    _m(SC, "jupe-doeskin", "clothing", [], "a light brown suede skirt laid flat"),
    _m(SC, "chaussette", "clothing", ["sock"], "a pink and blue striped sock"),
    _m(SC, "gant-textured", "clothing", [], "a red and black motorcycle glove"),
    _m(SC, "folded_clothes", "clothing", [], "a pile of folded clothes in red, green and blue"),
    # ---- boxes ----
    _m(C0, "ammoBox", "box", ["crate"], "a weathered wooden box with a lid"),
    _m(C0, "crate", "box", ["crate"], "a wooden crate"),
    _m(BY, "gift", "box", [], "a gift box in blue paper with a ribbon bow"),
    _m(BY, "sef-kasa", "box", ["safe"], "a grey steel safe with a dial"),
    _m(SC, "medicoscopia_box", "box", ["carton"], "a white and green cardboard medicine box"),
    _m(SC, "cardboard-box", "box", ["carton"], "a closed cardboard box sealed with tape"),
    _m(C0, "box", "box", ["crate"], "a blue plastic storage crate"),
    _m(SC, "open-cardboard-box", "box", ["carton"], "an open cardboard box"),
    # ---- ashcans ----
    _m(C0, "dustbin", "ashcan", ["ashcan"], "a grey cylindrical dustbin with a slotted rim"),
    _m(KL, "park-trashcan", "ashcan", ["ashcan"], "a green slatted metal park litter bin"),
    _m(KL, "residential-trashcan", "ashcan", ["ashcan"], "a green wheeled rubbish bin with a black lid"),
    _m(KL, "bullet-trash-can", "ashcan", ["ashcan"], "a white bullet-shaped trash can with a swing flap"),
    _m(KL, "recycling-bin", "ashcan", ["ashcan"], "an open dark blue plastic recycling bin"),
    # ---- animals ----
    _m(C0, "chicken", "animal", ["hen"], "a brown hen"),
    _m(C0, "horse2", "animal", ["horse"], "a chestnut horse, walking"),
    _m(BY, "bulldog", "animal", ["dog"], "a tan and white bulldog with a studded collar"),
    _m(BY, "horse", "animal", ["horse"], "a light brown horse, standing"),
    _m(SC, "cat", "animal", ["domestic cat"], "a black and white cat, sitting"),
    _m(SC, "dog", "animal", ["dog"], "a light brown dog, sitting"),
    _m(BY, "siameseCat", "animal", ["Siamese cat"], "a Siamese cat, walking"),
    _m(SC, "rabbit", "animal", ["rabbit"], "a white rabbit, sitting"),
    # ---- measuring instruments ----
    _m(C0, "ruler", "measuring instrument", ["rule"], "a blue plastic ruler"),
    _m(C0, "cuckooClock", "measuring instrument", ["clock"], "a brown wooden cuckoo clock with a pendulum"),
    _m(BY, "thermometer", "measuring instrument", [], "a grey digital thermometer (weather station) on a stand"),
    _m(BY, "kitchenScale", "measuring instrument", ["scale"], "a green kitchen scale with a dial and a grey pan"),
    _m(KL, "tape-measure", "measuring instrument", [], "a black tape measure with the yellow tape drawn out"),
    _m(SC, "montre-with-pose", "measuring instrument", ["watch"], "an analogue wristwatch with a brown leather strap, buckled"),
    _m(SC, "electronicScale", "measuring instrument", ["scale"], "a flat grey electronic kitchen scale"),
    # ---- tools ----
    _m(C0, "cissors_swap", "tool", [], "a pair of scissors with orange handles"),
    _m(BY, "kitchenKnife", "tool", [], "a kitchen knife with a black handle"),
    _m(SC, "scie-egoine", "tool", [], "a handsaw with a black handle"),
    _m(SC, "pelle", "tool", ["shovel"], "a square-bladed shovel with a D handle"),
    _m(SC, "perceuse-electrique", "tool", ["power drill"], "a green cordless power drill"),
    _m(SC, "marteau", "tool", ["hammer"], "a hammer with a red and wooden handle"),
    _m(SC, "tournevis", "tool", ["screwdriver"], "a screwdriver with a red handle"),
    # ---- musical instruments ----
    _m(C0, "pianoAQueue", "musical instrument", ["grand piano"], "a black grand piano with the lid open"),
    _m(C0, "electricGuitar", "musical instrument", ["electric guitar"], "a purple electric guitar on a stand"),
    _m(BY, "piano", "musical instrument", ["upright"], "a black upright piano"),
    _m(BY, "xylophone", "musical instrument", ["marimba"], "a toy xylophone with rainbow bars and two mallets"),
    _m(KL, "MIDI-keyboard", "musical instrument", [], "a black MIDI keyboard"),
    # ---- food ----
    _m(C0, "butter", "food", [], "a block of butter on a metal butter dish"),
    _m(C0, "bread", "food", [BREAD], "a round loaf of bread, partly sliced"),
    _m(C0, "cupcake", "food", [], "a cupcake with whipped cream and a cherry in a striped case"),
    _m(C0, "hotDog", "food", ["hotdog"], "a hot dog with mustard and red sauce"),
    _m(BY, "hamburger", "food", ["cheeseburger"], "a cheeseburger with lettuce"),
    _m(SC, "apples", "food", ["apple"], "red and yellow apples in a dark blue fruit bowl"),
    _m(SC, "birthday_cake", "food", [], "a chocolate birthday cake with candles on a plate"),
    _m(SC, "roasted-chicken", "food", [], "a roasted chicken"),
    # ---- toys ----
    _m(C0, "caballito", "toy", [], "a small wooden rocking horse, orange and red"),
    _m(C0, "cartoon_biplane", "toy", [], "a wooden toy biplane in red and yellow"),
    _m(C0, "housePuzzle", "toy", ["jigsaw puzzle"], "a red and orange wooden jigsaw puzzle of a house"),
    _m(C0, "teddyBear", "toy", ["teddy"], "a brown teddy bear, sitting"),
    _m(BY, "carrito-de-madera", "toy", [], "a wooden toy vintage car"),
    _m(BY, "toyTrain", "toy", [], "a toy train of coloured blocks on red wheels"),
    _m(SC, "doll", "toy", [], "a baby doll in pink clothes, sitting"),
    _m(BY, "rubix2", "toy", [], "a Rubik's cube"),
)
"""Every candidate that fits a category, with the labels written for it (see the module docstring)."""


def chosen_members(members: tuple[Member, ...] = MEMBERS, per_category: int = PER_CATEGORY) -> list[Member]:
    """At most ``per_category`` members per category, taken in turn from the catalogs (see the docstring)."""
    catalogs = {stem: read_catalog(find_catalog(stem)) for stem in CATALOGS}
    order = {stem: {it.model.split("/")[1]: it.index for it in catalogs[stem].items} for stem in CATALOGS}
    chosen: list[Member] = []
    for category in CATEGORIES:
        queues = [
            sorted((m for m in members if m.category == category and m.catalog == stem), key=lambda m: order[m.catalog][m.folder])
            for stem in CATALOGS
        ]
        picked: list[Member] = []
        while len(picked) < per_category and any(queues):
            for queue in queues:
                if queue and len(picked) < per_category:
                    picked.append(queue.pop(0))
        chosen += picked
    return chosen


def item_of(catalog: Catalog, folder: str) -> CatalogItem:
    for item in catalog.items:
        if item.model.split("/")[1] == folder:
            return item
    raise SystemExit(f"{catalog.path}: no model folder {folder}")


def member_name(member: Member) -> str:
    short = {"BlendSwap-CC-0": "cc0", "BlendSwap-CC-BY": "ccby", "KatorLegaz": "kl", "Scopia": "scopia"}[member.catalog]
    return f"{short}_{re.sub(r'[^A-Za-z0-9]+', '_', member.folder).strip('_').lower()}"


def _blendswap_url(folder: Path) -> str | None:
    for path in folder.iterdir():
        if "license" in path.name.lower():
            match = re.search(r"blendswap\.com/blends/view/(\d+)", path.read_text("utf-8", "replace"))
            if match:
                return f"http://www.blendswap.com/blends/view/{match.group(1)}"
    return None


def _scopia_eteks_models(catalog: Catalog) -> set[str]:
    import zipfile

    with zipfile.ZipFile(catalog.path) as archive:
        text = archive.read("LICENSE.TXT").decode("latin-1")
    part = text.split("following models:", 1)[1].split("(C)", 1)[0]
    return {line[2:].strip() for line in part.splitlines() if line.startswith("- ")}


def provenance(member: Member, catalog: Catalog, item: CatalogItem, eteks: set[str]) -> dict[str, str]:
    """``source``, ``licence`` and ``attribution`` of a member, from its catalog."""
    source = f"{PACKAGE} {PACKAGE_VERSION} ({member.catalog}.sh3f)"
    converted = "cleaned and converted to OBJ for Sweet Home 3D by Emmanuel Puybaret (eTeks)"
    if member.catalog.startswith("BlendSwap"):
        url = _blendswap_url(materialize(catalog.member_path(item)).parent)
        where = f"Blend Swap, {url}" if url else "Blend Swap"
        licence = "CC0 1.0 (public domain)" if member.catalog == "BlendSwap-CC-0" else "CC BY 3.0"
        return {
            "source": source,
            "licence": licence,
            "attribution": f"'{item.name}' by {item.creator} ({where}); {converted}",
        }
    if member.catalog == "KatorLegaz":
        return {
            "source": source,
            "licence": "CC BY 3.0 US",
            "attribution": f"'{item.name}' (C) Andrew Kator & Jennifer Legaz; {converted}",
        }
    owner = (
        "Emmanuel Puybaret / eTeks and Scopia Visual Interfaces Systems, s.l. (http://www.scopia.es)"
        if member.folder in eteks
        else "Scopia Visual Interfaces Systems, s.l. (http://www.scopia.es)"
    )
    return {"source": source, "licence": "CC BY 3.0", "attribution": f"'{item.name}' (C) {owner}"}


def _toml_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_suite(members: list[Member]) -> None:
    catalogs = {stem: read_catalog(find_catalog(stem)) for stem in CATALOGS}
    eteks = _scopia_eteks_models(catalogs["Scopia"])
    counts = defaultdict(int)
    for m in members:
        counts[m.category] += 1
    lines = [
        "# household3d: modelled household objects of Sweet Home 3D's furniture catalogs, in categories.",
        "#",
        "# Written by tools/household3d_suite.py from its hand-written table (labels and categories from what",
        "# each object is, before any network saw it) and the catalogs of Debian's sweethome3d-furniture 1.8",
        "# (apt-get install sweethome3d-furniture). Every member has distinct geometry; objects kept for",
        "# independent checks are never members. Provenance and licences: ATTRIBUTION.md.",
        "",
        'name = "household3d"',
        "description = "
        + _toml_string(
            f"{len(members)} modelled household objects in {len(counts)} categories (Sweet Home 3D furniture "
            "catalogs: Blend Swap CC-0 / CC-BY, KatorLegaz, Scopia); see ATTRIBUTION.md"
        ),
        'networks = ["efficientnet_lite0", "efficientnet_lite1", "efficientnet_lite2"]',
        "",
        "# 210 views: every second azimuth of the paper's 420-view grid (12 degree steps, its 7 rings). Measured with",
        "# Lite0 (benchmarks/bench_household3d.py): the smallest subset of the grid whose area-vote labels differ from",
        "# the full grid's for at most 2 % of the members (2 of 170); the full grid takes 21 min on 2 cores.",
        "[views]",
        "azimuth_step = 12",
        "",
        "[negatives]",
        'photos = ["bundled"]',
        "other_objects = true",
        "",
        "# Category word -> WordNet 3.0 noun synset; no category lies below another.",
        "[categories]",
        *(f"{_toml_string(word)} = {_toml_string(synset)}" for word, synset in CATEGORIES.items()),
        "",
    ]
    attribution = [
        "# household3d: provenance and licences",
        "",
        f"The models stay in Debian's `{PACKAGE}` package ({PACKAGE_VERSION}; `/usr/share/sweethome3d/furniture/*.sh3f`),",
        "Sweet Home 3D furniture catalogs by Emmanuel Puybaret / eTeks; viewvote ships only this manifest.",
        "The catalogs' licences: Blend Swap CC-0 (public domain, CC0 1.0), Blend Swap CC-BY (CC BY 3.0, each",
        "model's author named below), KatorLegaz (CC BY 3.0 US, Andrew Kator & Jennifer Legaz), Scopia",
        "(CC BY 3.0, Emmanuel Puybaret / eTeks and Scopia Visual Interfaces Systems, s.l.). Models were",
        "cleaned and converted to OBJ by Emmanuel Puybaret.",
        "",
        "| member | category | model | licence | attribution |",
        "|---|---|---|---|---|",
    ]
    current = None
    for member in members:
        catalog = catalogs[member.catalog]
        item = item_of(catalog, member.folder)
        info = provenance(member, catalog, item, eteks)
        if member.category != current:
            current = member.category
            lines += [f"# ---- {current} ({counts[current]}) " + "-" * max(4, 80 - len(current)), ""]
        lines += [
            "[[objects]]",
            f"name = {_toml_string(member_name(member))}",
            f"files = [{_toml_string(f'sh3f:{member.catalog}/{item.model}')}]",
            f"up = {_toml_string(item.up)}",
            f"category = {_toml_string(member.category)}",
            f"labels = [{', '.join(_toml_string(label) for label in member.labels)}]",
            f"what = {_toml_string(member.what)}",
            f"source = {_toml_string(info['source'])}",
            f"licence = {_toml_string(info['licence'])}",
            f"attribution = {_toml_string(info['attribution'])}",
            "",
        ]
        attribution.append(
            f"| `{member_name(member)}` | {member.category} | `{member.catalog}.sh3f!/{item.model}` | {info['licence']} | "
            f"{info['attribution'].replace('|', '/')} |"
        )
    SUITE_DIR.mkdir(parents=True, exist_ok=True)
    (SUITE_DIR / "suite.toml").write_text("\n".join(lines).rstrip() + "\n", "utf-8")
    (SUITE_DIR / "ATTRIBUTION.md").write_text("\n".join(attribution) + "\n", "utf-8")
    print(f"wrote {SUITE_DIR / 'suite.toml'}: {len(members)} members in {len(counts)} categories")


def check(members: list[Member]) -> int:
    """Duplicate groups and near copies among the members, and any match with a kept-out model."""
    catalogs = {stem: read_catalog(find_catalog(stem)) for stem in CATALOGS}
    problems = 0
    kept = []
    for stem, model in KEPT_OUT_MODELS:
        path = materialize(catalogs[stem].member_path(catalogs[stem].item(model)))
        kept.append((model, model_sha256(path), mesh_signature([path])))
    signatures = {}
    for member in members:
        item = item_of(catalogs[member.catalog], member.folder)
        path = materialize(catalogs[member.catalog].member_path(item))
        for text in (member.folder, item.name, item.model, member.what, *item.tags):
            if KEPT_OUT_WORDS.search(text):
                print(f"KEPT OUT by name: {member_name(member)}: {text}")
                problems += 1
        signature = mesh_signature([path])
        digest = model_sha256(path)
        for model, kept_digest, kept_signature in kept:
            if digest == kept_digest or signature.is_copy_of(kept_signature):
                print(f"KEPT OUT by content: {member_name(member)} matches {model}")
                problems += 1
        signatures[member_name(member)] = signature
    groups = defaultdict(list)
    for name, signature in signatures.items():
        groups[signature.key].append(name)
    for names in groups.values():
        if len(names) > 1:
            print("duplicate group:", names)
            problems += 1
    names = list(signatures)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if signatures[a].distance(signatures[b]) < NEAR:
                print(f"near copies: {a} {b} ({signatures[a].distance(signatures[b]):.3f})")
                problems += 1
    print(f"{len(members)} members checked, {problems} problems")
    return 1 if problems else 0


def sheets(members: tuple[Member, ...], out: Path) -> None:
    """Two rendered views of every candidate per tile, 24 tiles a sheet (for writing labels; no network)."""
    from PIL import Image, ImageDraw

    from viewvote.model.model3d import load_model
    from viewvote.render import Renderer, RenderSettings
    from viewvote.views import ViewSphere

    views = ViewSphere().views()
    pick = [min(views, key=lambda v: abs(v.azimuth - az) + abs(v.polar - po)) for az, po in ((42, 60), (222, 90))]
    size, columns, per_sheet = 160, 4, 24
    catalogs = {stem: read_catalog(find_catalog(stem)) for stem in CATALOGS}
    renderer = Renderer()
    out.mkdir(parents=True, exist_ok=True)
    for start in range(0, len(members), per_sheet):
        chunk = members[start : start + per_sheet]
        rows = -(-len(chunk) // columns)
        sheet = Image.new("RGB", (columns * 2 * size, rows * (size + 14)), (200, 200, 200))
        draw = ImageDraw.Draw(sheet)
        for i, member in enumerate(chunk):
            x, y = (i % columns) * 2 * size, (i // columns) * (size + 14)
            item = item_of(catalogs[member.catalog], member.folder)
            model = load_model(catalogs[member.catalog].member_path(item), up=item.up)
            (batch,) = renderer.iter_batches(model, pick, RenderSettings(size=size), batch_size=2)
            for k in range(2):
                sheet.paste(Image.fromarray(batch.images[k]), (x + k * size, y + 14))
            draw.rectangle([x, y, x + 2 * size - 1, y + 13], fill=(255, 255, 255))
            draw.text((x + 2, y + 1), f"{member_name(member)} [{member.category}]", fill=(0, 0, 0))
        sheet.save(out / f"sheet{start // per_sheet:02d}.png")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("write", help="write suite.toml and ATTRIBUTION.md")
    sub.add_parser("check", help="duplicates, near copies and kept-out matches among the members")
    sheet = sub.add_parser("sheets", help="contact sheets of every candidate")
    sheet.add_argument("out", type=Path)
    args = parser.parse_args()
    if args.command == "sheets":
        sheets(MEMBERS, args.out)
        return 0
    members = chosen_members()
    if args.command == "check":
        return check(members)
    write_suite(members)
    return 0


if __name__ == "__main__":
    sys.exit(main())
